"""Fixtures: `rcaapf sim` as a separate process serving MAVLink over loopback UDP.

Every test gets its own vehicle (`vehicle`, or `sim(...)` for another scenario or speed), started
with `--speed SPEED`, and killed when the test ends, whatever happened. Every wait is bounded, and
a per-test watchdog ends a test that hangs anyway (SIGALRM, then a hard exit; the vehicle dies
with pytest through PR_SET_PDEATHSIG).

Environment:
  RCAAPF_BIN           the binary (default: target/release/rcaapf of this repository)
  GCS_SPEED            simulation speed factor (default 10)
  GCS_TEST_TIMEOUT_S   wall-clock limit of one test (default 240)
"""

import ctypes
import faulthandler
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PLANS = REPO / "mission_plans"
BIN = Path(os.environ.get("RCAAPF_BIN", REPO / "target" / "release" / "rcaapf"))
SPEED = float(os.environ.get("GCS_SPEED", "10"))
TEST_TIMEOUT_S = float(os.environ.get("GCS_TEST_TIMEOUT_S", "240"))
READY_LINE = "rcaapf sim: serving MAVLink"
READY_TIMEOUT_S = 30.0
# Ports of the vehicle's links (PX4 SITL layout): local port -> the port it sends to first.
VEHICLE_GCS_PORT, GCS_PORT = 18570, 14550
VEHICLE_API_PORT, API_PORT = 14580, 14540
VEHICLE_ONBOARD_PORT, ONBOARD_PORT = 14280, 14030

_PR_SET_PDEATHSIG = 1


def die_with_parent():
    """preexec_fn: the child gets SIGKILL when pytest dies (e.g. the hard watchdog)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def read_lines(proc, lines, log, on_line=None):
    """Reader thread body: the child's output lines into `lines` and the open `log`."""
    for raw in proc.stdout:
        line = raw.decode("utf-8", "replace").rstrip("\n")
        lines.append(line)
        log.write(line + "\n")
        log.flush()
        if on_line is not None:
            on_line(line)


def terminate(proc):
    """SIGTERM, then SIGKILL after 5 s."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


class Vehicle:
    """One `rcaapf sim` process. Its stdout and stderr go to `log_path` and to `lines`."""

    def __init__(self, scenario, speed, extra_args, log_path):
        scenario = Path(scenario)
        if not scenario.is_absolute():
            scenario = PLANS / scenario
        self.scenario = scenario
        self.speed = speed
        self.cmd = [str(BIN), "sim", "--scenario", str(scenario), "--speed", str(speed),
                    *map(str, extra_args)]
        self.log_path = log_path
        self.lines = []
        self.ready = threading.Event()
        self.proc = None
        self._reader = None

    def start(self):
        if not BIN.exists():
            pytest.fail(f"{BIN} does not exist: run `cargo build --release` first")
        self._log = open(self.log_path, "w", encoding="utf-8", errors="replace")
        self.t_start = time.monotonic()
        self.proc = subprocess.Popen(
            self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, preexec_fn=die_with_parent, cwd=REPO)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not self.ready.wait(0.05):
            if self.proc.poll() is not None:
                self._reader.join(2)
                pytest.fail(f"`{' '.join(self.cmd)}` exited with {self.proc.returncode} before "
                            f"printing {READY_LINE!r}:\n{self.tail()}")
            if time.monotonic() > deadline:
                pytest.fail(f"`{' '.join(self.cmd)}` did not print {READY_LINE!r} within "
                            f"{READY_TIMEOUT_S:.0f} s:\n{self.tail()}")
        return self

    def _read(self):
        read_lines(self.proc, self.lines, self._log,
                   lambda line: self.ready.set() if READY_LINE in line else None)

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def tail(self, n=40):
        return "\n".join(self.lines[-n:]) or "(no output)"

    def stop(self):
        """Kills the process; returns a list of problems seen (crash, panic)."""
        problems = []
        if self.proc is None:
            return problems
        rc = self.proc.poll()
        if rc is not None:
            problems.append(f"the vehicle exited by itself during the test with code {rc}")
        else:
            terminate(self.proc)
        if self._reader is not None:
            self._reader.join(5)
        self._log.close()
        if any("panicked" in l for l in self.lines):
            problems.append("the vehicle panicked")
        return problems


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, f"rep_{rep.when}", rep)


@pytest.fixture
def sim(request, tmp_path):
    """Factory: sim(scenario="no_fault.toml", speed=SPEED, args=()) starts a vehicle."""
    started = []

    def start(scenario="no_fault.toml", speed=SPEED, args=()):
        v = Vehicle(scenario, speed, args, tmp_path / f"vehicle{len(started)}.log")
        started.append(v)
        return v.start()

    yield start
    problems = []
    for v in started:
        p = v.stop()
        # Shown by pytest for failing tests.
        print(f"--- {' '.join(v.cmd)} (exit {v.proc.returncode if v.proc else None}); "
              f"last output:\n{v.tail(25)}")
        problems += p
    call = getattr(request.node, "rep_call", None)
    if problems and not (call is not None and call.failed):
        # (When the test itself failed, its report already carries the vehicle's output.)
        pytest.fail("; ".join(problems) + ":\n" + started[0].tail())


@pytest.fixture
def vehicle(sim):
    """The no-fault default mission's vehicle at the default speed factor."""
    return sim()


class TestTimeout(Exception):
    pass


@pytest.fixture(autouse=True)
def _watchdog(request):
    marker = request.node.get_closest_marker("timeout_s")
    limit = float(marker.args[0]) if marker else TEST_TIMEOUT_S

    def on_alarm(signum, frame):
        raise TestTimeout(f"test exceeded its {limit:.0f} s wall-clock limit")

    def hard_exit():
        sys.stderr.write(f"\n{request.node.nodeid}: still running {limit + 30:.0f} s after its "
                         "start, aborting the whole run\n")
        faulthandler.dump_traceback(all_threads=True)
        os._exit(3)

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, limit)
    hard = threading.Timer(limit + 30, hard_exit)
    hard.daemon = True
    hard.start()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        hard.cancel()
