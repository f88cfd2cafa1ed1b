#!/usr/bin/env python3
"""Times `rcaapf plan` (robust planner) on worlds at the size limits (1,000 circles and polygon
vertices in all) and beyond them (refused), printing wall time, peak memory, exit code and
outcome per world. A benchmark to read, not a test: the figures depend on the machine.

    cargo build --release && python3 tools/bench_plan_limits.py [target/release/rcaapf]

Needs GNU time (/usr/bin/time) for the peak memory.
"""
import json
import math
import os
import random
import subprocess
import sys
import tempfile
import time


def star(n, cx, cy, r):
    """A simple star-shaped polygon of n vertices around (cx, cy)."""
    return [[cx + (r + 0.25 * r * math.sin(7 * 2 * math.pi * i / n)) * math.cos(2 * math.pi * i / n),
             cy + (r + 0.25 * r * math.sin(7 * 2 * math.pi * i / n)) * math.sin(2 * math.pi * i / n)]
            for i in range(n)]


def world(circles, polygons, size_m):
    rng = random.Random(1)
    cs = []
    while len(cs) < circles:
        n, e = rng.uniform(0, size_m), rng.uniform(0, size_m)
        if min(n, e) > 5 and max(n, e) < size_m - 5:
            cs.append({"north_m": n, "east_m": e, "radius_m": 0.05})
    return {
        "area": {"north_min_m": 0, "north_max_m": size_m, "east_min_m": 0, "east_max_m": size_m},
        "start": {"north_m": 2, "east_m": 2},
        "goal": {"north_m": size_m - 2, "east_m": size_m - 2},
        "obstacles": cs,
        "polygons": [{"vertices": p} for p in polygons],
        "vehicle_radius_m": 0.5,
    }


CASES = [
    ("1,000 circles (limit)", lambda: world(1000, [], 1000)),
    ("1 polygon of 1,000 vertices (limit)", lambda: world(0, [star(1000, 50, 50, 20)], 100)),
    ("500 circles + a 500-vertex polygon (limit)",
     lambda: world(500, [star(500, 520, 480, 200)], 1000)),
    ("1,000 circles + a 1,000-vertex polygon (refused)",
     lambda: world(1000, [star(1000, 520, 480, 200)], 1000)),
    ("1 polygon of 10,000 vertices (refused)", lambda: world(0, [star(10000, 50, 50, 20)], 100)),
    ("10,000 circles (refused)", lambda: world(10000, [], 1000)),
    ("1,000,000 circles (refused)", lambda: world(1000000, [], 10000)),
]


def main():
    binary = sys.argv[1] if len(sys.argv) > 1 else "target/release/rcaapf"
    with tempfile.TemporaryDirectory() as d:
        print(f"{'world':50} {'wall s':>8} {'peak MB':>8} {'exit':>4}  outcome")
        for name, make in CASES:
            path = os.path.join(d, "w.json")
            with open(path, "w") as f:
                json.dump(make(), f)
            with open(os.path.join(d, "out"), "w+b") as out_f, \
                    open(os.path.join(d, "err"), "w+b") as err_f:
                t0 = time.monotonic()
                # GNU time measures the peak memory of rcaapf alone (this process's pages, which
                # a child of it carries until it runs another program, would count otherwise).
                rss_file = os.path.join(d, "rss")
                code = subprocess.call(["/usr/bin/time", "-q", "-f", "%M", "-o", rss_file,
                                        binary, "plan", "--world", path, "--compact"],
                                       stdout=out_f, stderr=err_f)
                wall = time.monotonic() - t0
                out_f.seek(0)
                err_f.seek(0)
                out, err = out_f.read(), err_f.read()
            rss_mb = int(open(rss_file).read().split()[-1]) / 1024
            try:
                outcome = json.loads(out)["outcome"]
            except ValueError:
                outcome = err.decode().strip().splitlines()[-1][:90] if err else "?"
            print(f"{name:50} {wall:8.2f} {rss_mb:8.0f} {code:4}  {outcome}")


if __name__ == "__main__":
    main()
