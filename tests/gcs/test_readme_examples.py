"""The README's quick start, run as a user runs it.

docs/examples/ holds the quick-start examples and README.md shows each in a fenced block. The
first test checks that every block of an example is its file byte for byte. The others fly each
example against its own `rcaapf sim` on the no-fault scenario (conftest.py's fixtures, loopback
UDP): the pymavlink and MAVSDK scripts run as `python FILE`, the MAVProxy commands are typed into
`mavproxy.py` one line at a time, each after the reply a user waits for. A judge on another of
the vehicle's links records SIM_STATE, the ground truth, and each flight must have climbed to the
example's altitude, passed its waypoints in order, landed where the example lands and disarmed,
while the example printed its progress.
"""

import ast
import math
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import REPO, die_with_parent, terminate
from mavhelpers import GPS_MARGIN_H_M, M, Link, closest_approach, truth_ne

EXAMPLES = REPO / "docs" / "examples"
README = REPO / "README.md"
# The examples the README shows: each must appear in it as a fenced block.
IN_README = ["pymavlink_mission.py", "mavsdk_mission.py", "mavproxy_commands.txt"]
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
ACCEPTANCE_M = 2.0      # NAV_ACC_RAD, the vehicle's default acceptance radius
# Simulated seconds an example's flight takes at most (about 90 s: 20 m up, 150 m, down).
FLIGHT_SIM_S = 200.0


def fenced_blocks(text):
    """The contents of the Markdown fenced blocks of `text` (between the fence lines)."""
    return re.findall(r"^```[^\n]*\n(.*?)^```$", text, flags=re.S | re.M)


def constants(path):
    """The module-level literal assignments of a Python file (name -> value)."""
    out = {}
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 \
                and isinstance(node.targets[0], ast.Name):
            try:
                out[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    return out


@pytest.mark.parametrize("name", IN_README)
def test_readme_block_is_its_file(name):
    blocks = fenced_blocks(README.read_text(encoding="utf-8"))
    text = (EXAMPLES / name).read_text(encoding="utf-8")
    assert text in blocks, (
        f"README.md has no fenced block equal to docs/examples/{name}: paste the file between "
        "the fence lines (or change the file)")


class Judge:
    """A pymavlink link on one of the vehicle's links that records the ground truth."""

    def __init__(self, url):
        self.link = Link(url)
        self.link.set_message_interval(M.MAVLINK_MSG_ID_SIM_STATE, 20)
        self.home = self.link.home()

    def run(self, cmd, timeout_s, log_path):
        """Runs `cmd` to its end (at most `timeout_s` wall s) while recording; its output."""
        with open(log_path, "w", encoding="utf-8", errors="replace") as log:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, cwd=REPO,
                                    preexec_fn=die_with_parent)
            lines = []
            reader = _Reader(proc.stdout, lines, log)
            deadline = time.monotonic() + timeout_s
            while proc.poll() is None and time.monotonic() < deadline:
                self.link.pump(0.2)
            if proc.poll() is None:
                terminate(proc)
                reader.join()
                pytest.fail(f"`{' '.join(map(str, cmd))}` did not end within {timeout_s:.0f} s;"
                            " its output:\n" + "\n".join(lines[-30:]))
            reader.join()
        self.link.pump(0.5)
        return proc.returncode, lines

    def check_flight(self, alt_m, waypoints_ne_m, land_ne_m, cruise_m_s=None):
        """Problems (strings) of the recorded flight against the example's numbers."""
        home, truth = self.home, self.link.truth
        if len(truth) < 100:
            return [f"only {len(truth)} SIM_STATE messages recorded"]
        problems = []
        top = max(t.alt - home.alt for t in truth)
        print(f"truth climbed to {top:.1f} m")
        if not alt_m - 1.5 <= top <= alt_m + 3.0:
            problems.append(f"truth climbed to {top:.1f} m above home, the example flies at "
                            f"{alt_m} m")
        last_i = 0
        for n, e in waypoints_ne_m:
            lat, lon = home.to_latlon(n, e)
            d, i = closest_approach(home, truth, lat, lon, last_i)
            print(f"waypoint ({n:.1f}, {e:.1f}): truth passed {d:.2f} m from it")
            if not d <= ACCEPTANCE_M + GPS_MARGIN_H_M:
                problems.append(f"waypoint ({n:.1f}, {e:.1f}): truth passed {d:.2f} m from it (after "
                                f"the previous one), more than {ACCEPTANCE_M} + "
                                f"{GPS_MARGIN_H_M} m")
            else:
                last_i = i
        end = truth[-1]
        n, e = truth_ne(home, end)
        off = math.hypot(n - land_ne_m[0], e - land_ne_m[1])
        print(f"landed {off:.2f} m from ({land_ne_m[0]:.1f}, {land_ne_m[1]:.1f})")
        if off > 2.0 + GPS_MARGIN_H_M:
            problems.append(f"landed at ({n:.1f}, {e:.1f}), {off:.1f} m from the landing point "
                            f"({land_ne_m[0]:.1f}, {land_ne_m[1]:.1f})")
        if abs(end.alt - home.alt) > 1.0 or math.hypot(end.vn, end.ve, end.vd) > 0.3:
            problems.append(f"not at rest on the ground at the end: {end}")
        if self.link.armed():
            problems.append("the vehicle is still armed")
        if cruise_m_s is not None:
            vmax = max(math.hypot(t.vn, t.ve) for t in truth)
            print(f"max horizontal truth speed {vmax:.2f} m/s")
            if not 0.8 * cruise_m_s <= vmax <= 1.2 * cruise_m_s + 0.5:
                problems.append(f"max horizontal truth speed {vmax:.2f} m/s, the example sets "
                                f"the cruise speed to {cruise_m_s} m/s")
        return problems

    def close(self):
        self.link.close()


class _Reader:
    """A thread reading a child's stdout lines into a list and a log."""

    def __init__(self, stream, lines, log):
        self.thread = threading.Thread(target=self._read, args=(stream, lines, log),
                                       daemon=True)
        self.thread.start()

    @staticmethod
    def _read(stream, lines, log):
        for raw in stream:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            lines.append(line)
            log.write(line + "\n")
            log.flush()

    def join(self):
        self.thread.join(5)


def expect_lines(lines, wanted):
    """Problems: each of `wanted` must be one of the printed lines, in this order."""
    i = 0
    for w in wanted:
        try:
            i = lines.index(w, i) + 1
        except ValueError:
            return [f"the example did not print {w!r} (after the lines before it); it printed:\n"
                    + "\n".join(lines)]
    return []


@pytest.mark.timeout_s(180)
def test_pymavlink_example_flies_its_mission(sim, tmp_path):
    script = EXAMPLES / "pymavlink_mission.py"
    c = constants(script)
    vehicle = sim("no_fault.toml")
    judge = Judge("udpin:0.0.0.0:14540")  # the API link; the example takes the GCS link
    try:
        rc, lines = judge.run([sys.executable, str(script)], FLIGHT_SIM_S / vehicle.speed + 30,
                              tmp_path / "example.log")
        problems = [] if rc == 0 else [f"exit code {rc}"]
        legs = c["LEGS_NE_M"]
        items = len(legs) + 1
        problems += expect_lines(lines, [f"mission uploaded: {items} items",
                                         "armed, mission started",
                                         *[f"reached item {k} of {items}" for k in range(items)],
                                         "landed and disarmed"])
        problems += judge.check_flight(c["ALT_M"], legs[:-1], legs[-1])
    finally:
        judge.close()
    assert not problems, "\n".join(problems)


@pytest.mark.timeout_s(180)
def test_mavsdk_example_flies_its_mission(sim, tmp_path):
    script = EXAMPLES / "mavsdk_mission.py"
    c = constants(script)
    vehicle = sim("no_fault.toml")
    judge = Judge("udpin:0.0.0.0:14550")  # the GCS link; the example takes the API link
    try:
        rc, lines = judge.run([sys.executable, str(script)], FLIGHT_SIM_S / vehicle.speed + 40,
                              tmp_path / "example.log")
        problems = [] if rc == 0 else [f"exit code {rc}"]
        wps = c["WAYPOINTS_NE_M"]
        problems += expect_lines(lines, [f"mission uploaded: {len(wps)} waypoints",
                                         "armed, taking off",
                                         f"mission progress {len(wps)}/{len(wps)}",
                                         "landing", "landed and disarmed"])
        # action.land() lands where the mission ended: at the last waypoint.
        problems += judge.check_flight(c["ALT_M"], wps, wps[-1])
    finally:
        judge.close()
    assert not problems, "\n".join(problems)


def read_wpl(path):
    """(command, lat, lon, alt) of each row of a QGC WPL 110 file."""
    rows = []
    for row in path.read_text().splitlines()[1:]:
        f = row.split("\t")
        rows.append((int(f[3]), float(f[8]), float(f[9]), float(f[10])))
    return rows


class MavProxy:
    """`mavproxy.py` as a child process: lines typed on its stdin, its output read back."""

    def __init__(self, workdir, log_path):
        self.cmd = [sys.executable, str(MAVPROXY), "--master=udpin:0.0.0.0:14550",
                    f"--state-basedir={workdir}", f"--logfile={workdir / 'mav.tlog'}"]
        self.lines = []
        self.cursor = 0
        self._log = open(log_path, "w", encoding="utf-8", errors="replace")
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, cwd=workdir,
                                     preexec_fn=die_with_parent)
        self._reader = _Reader(self.proc.stdout, self.lines, self._log)

    def type(self, line):
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    def expect(self, pattern, timeout_s, judge):
        """Waits for an output line matching `pattern` after the last one expected, the judge
        recording meanwhile; the match."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            while self.cursor < len(self.lines):
                m = rx.search(self.lines[self.cursor])
                self.cursor += 1
                if m:
                    return m
            if time.monotonic() > deadline:
                pytest.fail(f"MAVProxy did not print {pattern!r} within {timeout_s:.0f} s; its "
                            "last output:\n" + "\n".join(self.lines[-30:]))
            judge.link.pump(0.1)

    def close(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()  # MAVProxy ends at the end of its input
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                terminate(self.proc)
        self._reader.join()
        self._log.close()


@pytest.mark.timeout_s(240)
def test_mavproxy_commands_fly_their_mission(sim, tmp_path):
    if not MAVPROXY.exists():
        pytest.fail(f"{MAVPROXY} not installed (tests/gcs/requirements.txt pins MAVProxy)")
    commands = [c for c in (EXAMPLES / "mavproxy_commands.txt").read_text().splitlines() if c]
    vehicle = sim("no_fault.toml", speed=5)
    judge = Judge("udpin:0.0.0.0:14540")
    # The README runs MAVProxy from the repository root: the same relative paths here.
    (tmp_path / "docs").symlink_to(REPO / "docs")
    mp = MavProxy(tmp_path, tmp_path / "mavproxy.log")
    cruise, mission = None, None
    try:
        # A user waits for the parameter download before typing.
        mp.expect(r"Received \d+ parameters", 60, judge)
        for line in commands:
            mp.type(line)
            words = line.split()
            if words[:2] == ["param", "set"]:
                name, value = words[2], float(words[3])
                deadline, got = time.monotonic() + 10, None
                while got != pytest.approx(value) and time.monotonic() < deadline:
                    judge.link.pump(0.2)
                    got, _ = judge.link.param_get(name)
                assert got == pytest.approx(value), f"`{line}`: {name} on the vehicle is {got}"
                if name == "MPC_XY_CRUISE":
                    cruise = value
            elif words[:2] == ["wp", "load"]:
                mission = read_wpl(tmp_path / words[2])
                mp.expect(rf"Sent all {len(mission)} waypoints", 20, judge)
                mp.expect("MISSION_ACK: TYPE_MISSION: ACCEPTED", 10, judge)
            elif words == ["arm", "throttle"]:
                mp.expect(r"(^|> )ARMED$", 10, judge)
            elif words[:2] == ["long", "MISSION_START"]:
                mp.expect("COMMAND_ACK: MISSION_START: ACCEPTED", 10, judge)
            else:
                pytest.fail(f"this test does not know what `{line}` should answer: teach it")
        assert mission is not None, "the commands load no mission"
        mp.expect("Mode MISSION", 10, judge)
        mp.expect(r"(^|> )DISARMED$", FLIGHT_SIM_S / vehicle.speed + 30, judge)
        judge.link.pump(0.5)
        to_ne = judge.home.to_ne
        alt_m = max(alt for _, _, _, alt in mission)
        waypoints = [to_ne(lat, lon) for cmd, lat, lon, _ in mission
                     if cmd == M.MAV_CMD_NAV_WAYPOINT]
        land = [to_ne(lat, lon) for cmd, lat, lon, _ in mission if cmd == M.MAV_CMD_NAV_LAND]
        problems = judge.check_flight(alt_m, waypoints, land[-1], cruise)
    finally:
        mp.close()
        judge.close()
    assert not problems, "\n".join(problems)
