"""Three processes over loopback UDP: `rcaapf sim`, `rcaapf companion` on the vehicle's onboard
link, and this pymavlink ground station on the GCS link.

The script uploads the Figure 12 plan (mission and fence) from mission_plans/fig12.plan, arms,
starts the mission, and once the vehicle is on its first leg injects a GPS fault with
MAV_CMD_INJECT_FAILURE. It judges the flight from SIM_STATE (the truth):

- with the companion recovering (offset, drag, freeze, the paper's delay): the companion's
  STATUSTEXT reports the fault, the source switch and the resumed mission, and for the next 25 s
  of simulated time the vehicle's own position (GLOBAL_POSITION_INT, now fed by the companion's
  RSS/IMU estimate) stays within 10 m of the truth, and the vehicle lands within 10 m of the
  mission's goal without touching an obstacle on the way;
- a companion killed 35 s after the offset and started again rejoins and still lands the vehicle
  within 10 m of the goal;
- with `rcaapf companion --no-recovery`, the same offset is reported but nothing is switched,
  and the vehicle's position, following the faulty GPS, is 15 m or more off the truth within
  those 25 s, which diverts the vehicle towards the obstacle row west of its route.
"""

import json
import math
import subprocess
import threading

import pytest

from conftest import BIN, PLANS, REPO, die_with_parent, read_lines, terminate
from mavhelpers import FENCE, MISSION, M, Link, fence_clearance, fence_exclusions, truth_ne
from test_qgc_plan import qgc_plan_items

PREFIX = "RCAAPF:"
WINDOW_S = 25.0


class CompanionProcess:
    """`rcaapf companion` on the default onboard link; its event lines are kept."""

    def __init__(self, args, log_path):
        self.cmd = [str(BIN), "companion", *args]
        self.log = open(log_path, "w", encoding="utf-8", errors="replace")
        self.lines = []
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, preexec_fn=die_with_parent,
                                     cwd=REPO)
        self.reader = threading.Thread(target=read_lines, args=(self.proc, self.lines, self.log),
                                       daemon=True)
        self.reader.start()

    def events(self):
        out = []
        for line in list(self.lines):
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
        return out

    def stop(self):
        rc = self.proc.poll()
        if rc is None:
            terminate(self.proc)
        self.reader.join(5)
        self.log.close()
        return rc


def _goal_ne(home, mission):
    """The mission's last position (NE, m from home)."""
    last = [it for it in mission if it.x != 0 or it.y != 0][-1]
    return home.to_ne(last.x * 1e-7, last.y * 1e-7)


def _fly_with_fault(sim, tmp_path, failure_type, params, companion_args, to_landing=False,
                    restart_after_s=None):
    vehicle = sim("fig12_no_fault.toml")
    companion = CompanionProcess(companion_args, tmp_path / "companion.log")
    first = None
    link = Link("udpin:0.0.0.0:14550")
    try:
        link.set_message_interval(M.MAVLINK_MSG_ID_SIM_STATE, 20)
        home = link.home()
        plan = json.loads((PLANS / "fig12.plan").read_text())
        mission, fence = qgc_plan_items(plan)
        link.clear(MISSION)
        link.clear(FENCE)
        link.upload_ok(mission, MISSION)
        link.upload_ok(fence, FENCE)
        # The companion syncs (mission and fence download) before the flight starts.
        link.wait(lambda: any("monitoring" in e.get("event", "") for e in companion.events()),
                  30.0, "the companion's `monitoring` event")
        for name, value in params:
            link.param_set(name, value, M.MAV_PARAM_TYPE_REAL32)
        link.param_set("SYS_FAILURE_EN", 1, M.MAV_PARAM_TYPE_INT32)
        link.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), "ARM")
        link.wait_armed(True, 5.0)
        link.command_ok(M.MAV_CMD_MISSION_START, (0, 0), "MISSION_START")
        link.wait_mode("AUTO.MISSION", 5.0)
        # On the first leg, 50 m out, before the obstacle row.
        link.wait(lambda: link.truth and truth_ne(home, link.truth[-1])[0] >= 50.0,
                  120.0 / vehicle.speed + 30, "the vehicle 50 m along its first leg")
        ack = link.command(M.MAV_CMD_INJECT_FAILURE, (4, failure_type, 0))
        assert ack.result == M.MAV_RESULT_ACCEPTED, f"INJECT_FAILURE: {ack.result}"
        t0_ms = link.truth[-1].boot_ms
        i0 = len(link.truth)
        # The vehicle's estimate against the truth received just before it.
        est_err = []
        while link.truth[-1].boot_ms - t0_ms < WINDOW_S * 1e3:
            msg = link.recv("GLOBAL_POSITION_INT", timeout=WINDOW_S / vehicle.speed + 30,
                            what=f"{WINDOW_S} s of flight after the fault")
            tn = truth_ne(home, link.truth[-1])
            en = home.to_ne(msg.lat * 1e-7, msg.lon * 1e-7)
            est_err.append(math.hypot(tn[0] - en[0], tn[1] - en[1]))
        goal_m = None
        if restart_after_s is not None:
            # Kill the companion mid-recovery and start another on the same link: it must
            # rejoin (the autopilot is off GPS) and bring the vehicle home.
            link.wait(lambda: link.truth[-1].boot_ms - t0_ms >= restart_after_s * 1e3,
                      restart_after_s / vehicle.speed + 30, "the restart time")
            first = companion
            rc = first.stop()
            assert rc is None, f"the first companion exited by itself with {rc}"
            companion = CompanionProcess(companion_args, tmp_path / "companion2.log")
            link.wait(lambda: any(e.get("event") == "rejoined" for e in companion.events()),
                      60.0, "the restarted companion's `rejoined` event")
        if to_landing:
            # On to the landing (the companion reports it), the truth kept all the way.
            link.wait(lambda: any(e.get("event") == "landed" for e in companion.events()),
                      200.0 / vehicle.speed + 60, "the companion's `landed` event")
            tn = truth_ne(home, link.truth[-1])
            gn = _goal_ne(home, mission)
            goal_m = math.hypot(tn[0] - gn[0], tn[1] - gn[1])
        window = link.truth[i0:]
        circles, polys = fence_exclusions(home, fence)
        clearance = min(fence_clearance(circles, polys, truth_ne(home, t)) for t in window)
        texts = [t for t in link.statustext if t.startswith(PREFIX)]
        return max(est_err), clearance, texts, companion.events(), goal_m
    finally:
        link.close()
        rc = companion.stop()
        assert rc is None, f"the companion exited by itself with {rc}:\n" + "\n".join(
            companion.lines[-20:])


# MAV_CMD_INJECT_FAILURE types (PX4's FAILURE_TYPE) and the SIM_GPS_* magnitudes they take.
FAULTS = {
    "offset": (4, [("SIM_GPS_WRONG_N", 0.0), ("SIM_GPS_WRONG_E", 25.0)]),
    "drag": (5, [("SIM_GPS_SLOW_N", 0.0), ("SIM_GPS_SLOW_E", -1.0)]),
    "freeze": (2, []),
    "delay": (6, [("SIM_GPS_DELAY", 10.0)]),
}


@pytest.mark.timeout_s(240)
@pytest.mark.parametrize("kind", list(FAULTS))
def test_companion_recovers_from_an_injected_fault(sim, tmp_path, kind):
    ftype, params = FAULTS[kind]
    err, clearance, texts, events, goal_m = _fly_with_fault(sim, tmp_path, ftype, params, [],
                                                            to_landing=True)
    names = [e.get("event") for e in events]
    assert any(t.startswith(f"{PREFIX} fault_detected") for t in texts), \
        f"no fault_detected STATUSTEXT; companion said: {texts}"
    for ev in ("fault_detected", "source_switched", "mission_resumed"):
        assert ev in names, f"no {ev} event: {names}"
    print(f"{kind}: position error {err:.1f} m at most, clearance {clearance:.1f} m, "
          f"landed {goal_m:.1f} m from the goal")
    assert clearance > 0.0, f"hit an obstacle (clearance {clearance:.1f} m)"
    assert err <= 10.0, f"the vehicle's position {err:.1f} m off within {WINDOW_S} s of the fault"
    assert goal_m <= 10.0, f"landed {goal_m:.1f} m from the goal"


@pytest.mark.timeout_s(240)
def test_without_recovery_the_offset_diverts_the_vehicle(sim, tmp_path):
    ftype, params = FAULTS["offset"]
    err, clearance, texts, events, _ = _fly_with_fault(sim, tmp_path, ftype, params,
                                                       ["--no-recovery"])
    names = [e.get("event") for e in events]
    assert any(t.startswith(f"{PREFIX} fault_detected") for t in texts), \
        f"no fault_detected STATUSTEXT; companion said: {texts}"
    assert "source_switched" not in names, names
    print(f"no recovery: position error {err:.1f} m at most, clearance {clearance:.1f} m")
    assert err >= 15.0, f"the vehicle's position only {err:.1f} m off: not fooled"


@pytest.mark.timeout_s(300)
def test_a_companion_restarted_mid_recovery_still_brings_the_vehicle_home(sim, tmp_path):
    ftype, params = FAULTS["offset"]
    # Killed 10 s after the window of the recovery checks (35 s after the fault).
    err, clearance, texts, events, goal_m = _fly_with_fault(
        sim, tmp_path, ftype, params, [], to_landing=True, restart_after_s=WINDOW_S + 10.0)
    names = [e.get("event") for e in events]
    assert "rejoined" in names and "monitoring" not in names, names
    print(f"restarted: clearance {clearance:.1f} m, landed {goal_m:.1f} m from the goal")
    assert clearance > 0.0, f"hit an obstacle (clearance {clearance:.1f} m)"
    assert goal_m <= 10.0, f"landed {goal_m:.1f} m from the goal"
