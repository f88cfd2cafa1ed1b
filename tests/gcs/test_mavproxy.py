"""MAVProxy, unmodified, flies a mission: the console commands a user types against PX4 SITL.

MAVProxy (the pinned release in requirements.txt) runs as its own process on the GCS port
(udpin:0.0.0.0:14550), its commands written to its stdin as a user types them: `param set`,
`wp load` of a QGC WPL 110 file, `wp list`, `arm throttle`, `long MISSION_START`. Its own
printed replies are checked (vehicle detected, waypoints sent and accepted, the list read
back equal to the file, ARMED, the mode shown as PX4's, DISARMED after the landing), and the
flight is judged from the vehicle's SIM_STATE ground truth, read on the API link.

MAVProxy's `mode MISSION` does not work against PX4 (it hands pymavlink's set_mode_px4 the
mode map's tuple, which ends in a struct error in MAVProxy itself: the same with PX4's own
SITL), so the mission is started as PX4 users of MAVProxy do, with MAV_CMD_MISSION_START.
"""

import math
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import die_with_parent, terminate
from mavhelpers import (M, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, GPS_MARGIN_H_M, Item, Link,
                        check_waypoints_passed, deg_e7, truth_ne)

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
TAKEOFF_ALT = 15.0
CRUISE = 7.0  # MPC_XY_CRUISE set through MAVProxy (default 5)
# (north, east, alt above home, acceptance radius) south of home, clear of the obstacles.
WAYPOINTS = [(-50.0, 0.0, 20.0, 3.0), (-50.0, -60.0, 20.0, 3.0)]
LAND_NE = (0.0, -60.0)


class MavProxy:
    """`mavproxy.py` as a child process: commands to its stdin, its output lines read back."""

    def __init__(self, workdir, log_path):
        self.cmd = [sys.executable, str(MAVPROXY), "--master=udpin:0.0.0.0:14550",
                    f"--state-basedir={workdir}", f"--logfile={workdir / 'mav.tlog'}"]
        self.lines = []
        self.cursor = 0
        self._log = open(log_path, "w", encoding="utf-8", errors="replace")
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, cwd=workdir,
                                     preexec_fn=die_with_parent)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for raw in self.proc.stdout:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            self.lines.append(line)
            self._log.write(line + "\n")
            self._log.flush()

    def send(self, command):
        self.proc.stdin.write((command + "\n").encode())
        self.proc.stdin.flush()

    def expect(self, pattern, timeout, link=None, since=None):
        """Waits for an output line matching the regular expression `pattern` (re.search),
        after the last one expected (or from line `since`); keeps `link` (if any) receiving
        meanwhile. Returns the match."""
        text = pattern
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        i = self.cursor if since is None else since
        while True:
            while i < len(self.lines):
                m = rx.search(self.lines[i])
                if m:
                    self.cursor = i + 1
                    return m
                i += 1
            left = deadline - time.monotonic()
            if left <= 0:
                tail = "\n".join(self.lines[-30:])
                pytest.fail(f"MAVProxy did not print {text!r} within {timeout:.0f} s; "
                            f"last output:\n{tail}")
            if link is not None:
                link.pump(min(left, 0.2))
            else:
                time.sleep(min(left, 0.05))

    def close(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()  # MAVProxy ends at the end of its input
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                terminate(self.proc)
        self._reader.join(5)
        self._log.close()


def build_mission(home):
    """Take-off, two waypoints, a landing: the Items the judge checks, and the same items as
    the QGC WPL 110 text `wp load` reads (seq, current, frame, command, p1-p4, lat, lon, alt,
    autocontinue)."""
    items = [Item(M.MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (0.0, 0.0, 0.0, 0.0),
                  deg_e7(home.lat), deg_e7(home.lon), TAKEOFF_ALT, current=1)]
    for n, e, alt, acc in WAYPOINTS:
        lat, lon = home.to_latlon(n, e)
        items.append(Item(M.MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                          (0.0, acc, 0.0, 0.0), deg_e7(lat), deg_e7(lon), alt))
    lat, lon = home.to_latlon(*LAND_NE)
    items.append(Item(M.MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      (0.0, 0.0, 0.0, 0.0), deg_e7(lat), deg_e7(lon), 0.0))
    # The relative-altitude frame of the file is MAV_FRAME_GLOBAL_RELATIVE_ALT (3).
    rows = ["QGC WPL 110"]
    for seq, it in enumerate(items):
        p = "\t".join(f"{v:.6f}" for v in it.params)
        rows.append(f"{seq}\t{it.current}\t3\t{it.command}\t{p}\t{it.lat:.7f}\t{it.lon:.7f}\t"
                    f"{it.z:.6f}\t1")
    return items, "\n".join(rows) + "\n"


def read_wpl(path):
    """(command, lat, lon, alt, p2) of each row of a QGC WPL 110 file, in order."""
    out = []
    for row in Path(path).read_text().splitlines()[1:]:
        f = row.split("\t")
        out.append((int(f[3]), float(f[8]), float(f[9]), float(f[10]), float(f[5])))
    return out


@pytest.mark.timeout_s(240)
def test_mavproxy_console_flies_a_mission(sim, tmp_path):
    if not MAVPROXY.exists():
        pytest.fail(f"{MAVPROXY} not installed (tests/gcs/requirements.txt pins MAVProxy)")
    vehicle = sim(speed=5)
    # The judge's link: the API port, SIM_STATE (truth) at 20 Hz of simulated time.
    judge = Link("udpin:0.0.0.0:14540")
    mp = MavProxy(tmp_path, tmp_path / "mavproxy.log")
    try:
        judge.set_message_interval(M.MAVLINK_MSG_ID_SIM_STATE, 20)
        home = judge.home()
        items, wpl = build_mission(home)
        (tmp_path / "mission.txt").write_text(wpl)

        mp.expect("Detected vehicle 1:1", 30, judge)
        mp.expect("online system 1", 10, judge)
        # Its parameter download has to finish before `param set` knows the name. It asks
        # MAVFTP for `@PARAM/param.pck` first: the vehicle's NAK (no such file) sends it to
        # PARAM_REQUEST_LIST at once (unanswered, it waited for its FTP timeout first).
        received = int(mp.expect(r"Received (\d+) parameters", 60, judge).group(1))
        assert not any("FTP: request timed out" in l for l in mp.lines), \
            "MAVProxy's FTP request was left to time out"
        mp.send(f"param set MPC_XY_CRUISE {CRUISE}")
        deadline, got = time.monotonic() + 10, None
        while got != pytest.approx(CRUISE) and time.monotonic() < deadline:
            judge.pump(0.2)
            got, _ = judge.param_get("MPC_XY_CRUISE")
        assert got == pytest.approx(CRUISE), f"MPC_XY_CRUISE on the vehicle: {got}"
        count = judge.last["PARAM_VALUE"].param_count
        assert received == count, f"MAVProxy received {received} parameters of {count}"
        # MAVProxy's own copy follows the vehicle's PARAM_VALUE echo.
        mp.send("param show MPC_XY_CRUISE")
        line = mp.expect(r"MPC_XY_CRUISE\s+\S+$", 10, judge).group(0)
        assert line.split()[-1] == f"{CRUISE:.1f}", line

        mp.send("wp load mission.txt")
        mp.expect(rf"Sent all {len(items)} waypoints", 20, judge)
        mp.expect("MISSION_ACK: TYPE_MISSION: ACCEPTED", 10, judge)
        mp.send("wp list")
        mp.expect("Saved waypoints to", 20, judge)
        sent, listed = read_wpl(tmp_path / "mission.txt"), read_wpl(tmp_path / "way.txt")
        assert len(listed) == len(sent), f"`wp list` read {len(listed)} items, sent {len(sent)}"
        for k, (s, g) in enumerate(zip(sent, listed)):
            assert s[0] == g[0] and abs(s[1] - g[1]) < 1e-6 and abs(s[2] - g[2]) < 1e-6 \
                and abs(s[3] - g[3]) < 1e-3 and abs(s[4] - g[4]) < 1e-6, \
                f"item {k}: listed {g}, sent {s}"

        mp.send("arm throttle")
        mp.expect(r"(^|> )ARMED$", 10, judge)
        before = len(mp.lines)
        mp.send("long MISSION_START 0 0")
        mp.expect("COMMAND_ACK: MISSION_START: ACCEPTED", 10, judge)
        # MAVProxy names the mode from the HEARTBEAT's PX4 custom mode (AUTO.MISSION).
        mp.expect("Mode MISSION", 10, judge, since=before)
        t_start = len(judge.truth)
        mp.expect(r"(^|> )DISARMED$", 200.0 / vehicle.speed + 30, judge)
        judge.pump(0.5)
    finally:
        mp.close()
        judge.close()

    truth = judge.truth[t_start:]
    assert len(truth) > 100, f"only {len(truth)} SIM_STATE messages in the mission"
    problems = check_waypoints_passed(home, judge.truth, judge.reached,
                                      [(i, it) for i, it in enumerate(items) if 0 < i < 3], 2.0)
    assert not problems, "truth vs. waypoints:\n" + "\n".join(problems)
    top = max(t.alt - home.alt for t in truth)
    assert TAKEOFF_ALT - 1.0 < top < WAYPOINTS[0][2] + 3.0, f"truth climbed to {top:.1f} m"
    vmax = max(math.hypot(t.vn, t.ve) for t in truth)
    assert 0.8 * CRUISE <= vmax <= 1.2 * CRUISE + 0.5, \
        f"max horizontal truth speed {vmax:.2f} m/s, MPC_XY_CRUISE {CRUISE} set via MAVProxy"
    end = truth[-1]
    n, e = truth_ne(home, end)
    off = math.hypot(n - LAND_NE[0], e - LAND_NE[1])
    assert off <= 2.0 + GPS_MARGIN_H_M, f"landed {off:.1f} m from the landing item"
    assert abs(end.alt - home.alt) < 1.0, f"final truth altitude {end.alt - home.alt:.2f} m"
