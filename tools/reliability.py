#!/usr/bin/env python3
"""Writes docs/reliability.md from measured results only: the fuzz summary committed by
tools/fuzz.sh (fuzz/summary.json) and the result files the tests write into
target/reliability/*.json. Run it through tools/reliability.sh, which runs those tests first.

A result file is one JSON object:

    {"figure": "loss_rates", "value": 0.2, "unit": "...", "text": "...", "test": "tests/x.rs::name"}

`figure` groups files (FIGURES below gives the known ones, their title and how values of several
files combine: "sum" or "max"); `value` is a number; `test` names the test that measured it;
`unit` and `text` (optional) are shown beside the value. Files of an unknown figure are listed
under their own name. A known figure without a file is listed as not measured.

    python3 tools/reliability.py [ROOT] > docs/reliability.md
"""
import glob
import json
import os
import sys

# (figure, title, how several files combine, the test expected to write it when not in this tree)
FIGURES = [
    ("garbage_kinds", "Kinds of malformed datagram dropped and counted", "sum", None),
    ("flood_rates", "Flood rates held (datagrams/s)", "max", "the flood test of the link"),
    ("amplification_held", "Amplified requests held (datagrams/s)", "max", "the flood test of the link"),
    ("loss_rates", "Link loss rates held", "max", "the lossy-link tests"),
    ("restarts", "Restarts survived", "sum", "the companion and autopilot restart tests"),
    ("bad_flag_values", "Bad flag values refused (flag, range and value named)", "sum", None),
    ("bad_file_values", "Bad file values refused (file, field and range named)", "sum", None),
    ("size_limits", "Size limits enforced (file, field and limit named)", "sum", None),
]


def fmt(v):
    return f"{v:g}" if isinstance(v, float) else str(v)


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(
        os.path.dirname(os.path.abspath(__file__)))
    results = {}
    for p in sorted(glob.glob(os.path.join(root, "target", "reliability", "*.json"))):
        with open(p) as f:
            r = json.load(f)
        results.setdefault(r["figure"], []).append(r)
    fuzz_path = os.path.join(root, "fuzz", "summary.json")
    fuzz = json.load(open(fuzz_path))["targets"] if os.path.exists(fuzz_path) else {}

    out = []
    w = out.append
    w("# Reliability")
    w("")
    w("What the vehicle and the companion were measured to survive. Every figure comes from the")
    w("test or run named beside it; this page is written by `tools/reliability.sh` (which runs")
    w("those tests, then `tools/reliability.py`) and is not edited by hand.")
    w("")
    w("| figure | value | measured by |")
    w("|---|---|---|")
    known = {f[0] for f in FIGURES}
    rows = [(f, t, how, exp) for f, t, how, exp in FIGURES]
    rows += [(f, f, "sum", None) for f in sorted(results) if f not in known]
    for figure, title, how, expected in rows:
        rs = results.get(figure, [])
        if not rs:
            who = f" ({expected})" if expected else ""
            w(f"| {title} | not measured in this build | no result file{who} |")
            continue
        values = [r["value"] for r in rs]
        value = sum(values) if how == "sum" else max(values)
        unit = rs[0].get("unit", "")
        texts = "; ".join(r["text"] for r in rs if r.get("text"))
        cell = fmt(value) + (f" {unit}" if unit else "") + (f" ({texts})" if texts else "")
        tests = sorted({r["test"] for r in rs})
        w(f"| {title} | {cell} | {', '.join('`' + t + '`' for t in tests)} |")
    if fuzz:
        secs = sum(t["seconds"] for t in fuzz.values())
        w(f"| Fuzzing hours | {secs / 3600:.2f} h over {len(fuzz)} targets, "
          f"{sum(t['crashes'] for t in fuzz.values())} crashes, "
          f"{sum(t['hangs'] for t in fuzz.values())} hangs | `tools/fuzz.sh` (fuzz/summary.json) |")
    else:
        w("| Fuzzing hours | not measured | no fuzz/summary.json (`tools/fuzz.sh SECONDS`) |")
    for figure in ["garbage_kinds"]:
        for r in results.get(figure, []):
            if r.get("kinds"):
                w("")
                w("Malformed datagram kinds: " + ", ".join(r["kinds"]) + ".")
    limits = [r["limit"] for r in results.get("size_limits", []) if r.get("limit")]
    if limits:
        w("")
        w("Size limits tried (docs/formats.md, \"Size limits\"): "
          + ", ".join(l.replace("_", " ") for l in limits) + ".")
    w("")
    w("## Fuzzing")
    w("")
    if fuzz:
        w("Each target run by `tools/fuzz.sh SECONDS` (cargo-fuzz, libFuzzer, one process at the")
        w("lowest priority; `cov` and `ft` are libFuzzer's code-coverage and feature counts at the")
        w("end of the run). A crash or hang would stop its target and be kept for a test.")
        w("")
        w("| target | what it feeds | seconds | executions | cov | ft | crashes | hangs | run |")
        w("|---|---|---|---|---|---|---|---|---|")
        what = {
            "frame_codec": "the frame codec, any datagram",
            "vehicle_datagram": "the vehicle endpoint's datagram handler, lists of datagrams",
            "companion_inbound": "the companion's inbound handler, lists of datagrams",
            "scenario_parse": "scenario TOML to a simulation",
            "qgc_plan_parse": "QGroundControl .plan",
            "world_parse": "world JSON of `rcaapf plan`, then both planners",
            "settings_parse": "companion settings TOML",
        }
        for name, t in fuzz.items():
            w(f"| `{name}` | {what.get(name, '')} | {t['seconds']} | {t['executions']:,} | "
              f"{t['cov']} | {t['ft']} | {t['crashes']} | {t['hangs']} | {t['date']} |")
    else:
        w("No fuzz summary in this tree.")
    w("")
    w("## Result files")
    w("")
    w("A test that measures a figure writes `target/reliability/NAME.json`: `{\"figure\": ...,")
    w("\"value\": N, \"unit\": ..., \"text\": ..., \"test\": \"FILE::TEST\"}` (see")
    w("`tools/reliability.py`); `tools/reliability_tests.txt` lists the test targets")
    w("`tools/reliability.sh` runs.")
    print("\n".join(out))


if __name__ == "__main__":
    main()
