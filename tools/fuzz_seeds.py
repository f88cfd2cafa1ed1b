#!/usr/bin/env python3
"""Writes the seed corpora of the fuzz targets (fuzz/seeds/TARGET/) from a recorded flight and
the shipped input files. Deterministic for a given .tlog.

    target/release/rcaapf fly --out out/seedflight --log-hz 0
    python3 tools/fuzz_seeds.py out/seedflight/flight.tlog

Link seeds are in the input format of fuzz/src/lib.rs: records [ctl][len][body]; these are raw
datagrams (ctl bit 0 clear) of one frame each, with 2 time steps after each (ctl 0x10).
"""
import os
import re
import shutil
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEEDS = os.path.join(ROOT, "fuzz", "seeds")
VEHICLE = (1, 1)
STEP_CTL = 2 << 3


def frames(tlog):
    """(system, component, message id, frame bytes) of each frame of a .tlog."""
    out, i = [], 0
    while i + 8 < len(tlog):
        b = tlog[i + 8:]
        if b[0] == 0xFD and len(b) >= 12:
            n = 12 + b[1] + (13 if b[2] & 1 else 0)
            sysid, comp, mid = b[5], b[6], b[7] | b[8] << 8 | b[9] << 16
        elif b[0] == 0xFE and len(b) >= 8:
            n = 8 + b[1]
            sysid, comp, mid = b[3], b[4], b[5]
        else:
            raise SystemExit(f"not a frame at byte {i + 8}")
        out.append((sysid, comp, mid, bytes(b[:n])))
        i += 8 + n
    return out


def records(fs):
    return b"".join(bytes([STEP_CTL, len(f)]) + f for f in fs)


def write(target, name, data):
    d = os.path.join(SEEDS, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def first_of_each(fs):
    seen, out = set(), []
    for s, c, m, f in fs:
        if (s, c, m) not in seen:
            seen.add((s, c, m))
            out.append(f)
    return out


def main():
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    fs = frames(open(sys.argv[1], "rb").read())
    shutil.rmtree(SEEDS, ignore_errors=True)
    # The codec: one frame of each sender and id, and one datagram of ten frames.
    for k, f in enumerate(first_of_each(fs)):
        write("frame_codec", f"frame_{f[7] if f[0] == 0xFE else f[7] | f[8] << 8 | f[9] << 16}_{k}", f)
    write("frame_codec", "datagram_of_ten", b"".join(f for *_, f in fs[:10]))
    # The vehicle: what its peers sent, in order (the start of the flight, the mission upload)
    # and one of each kind.
    peers = [f for s, c, _, f in fs if (s, c) != VEHICLE]
    write("vehicle_datagram", "peers_first_60", records(peers[:60]))
    write("vehicle_datagram", "peers_60_to_120", records(peers[60:120]))
    write("vehicle_datagram", "peers_one_of_each",
          records(first_of_each([x for x in fs if (x[0], x[1]) != VEHICLE])))
    # The companion: what the vehicle sent, in order, and one of each kind.
    vehicle = [f for s, c, _, f in fs if (s, c) == VEHICLE]
    write("companion_inbound", "vehicle_first_200", records(vehicle[:200]))
    write("companion_inbound", "vehicle_one_of_each",
          records(first_of_each([x for x in fs if (x[0], x[1]) == VEHICLE])))
    # The file parsers: the shipped files.
    plans = os.path.join(ROOT, "mission_plans")
    for name in sorted(os.listdir(plans)):
        p = os.path.join(plans, name)
        if name.endswith(".toml"):
            write("scenario_parse", name, open(p, "rb").read())
        elif name.endswith(".plan") and not name.startswith("field_"):
            write("qgc_plan_parse", name, open(p, "rb").read())
    write("qgc_plan_parse", "field_10.plan", open(os.path.join(plans, "field_10.plan"), "rb").read())
    worlds = os.path.join(plans, "worlds")
    for name in sorted(os.listdir(worlds)):
        if name != "table1_n100_r0.json":
            write("world_parse", name, open(os.path.join(worlds, name), "rb").read())
    # The companion's settings: the example of src/companion/config.rs, and an empty file.
    doc = open(os.path.join(ROOT, "src", "companion", "config.rs")).read()
    lines = [l[4:] if l.startswith("//! ") else "" for l in doc.splitlines() if l.startswith("//!")]
    text = "\n".join(lines)
    example = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    write("settings_parse", "config_rs_example.toml", example.encode())
    write("settings_parse", "empty.toml", b"")


if __name__ == "__main__":
    main()
