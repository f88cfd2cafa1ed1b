"""A pymavlink ground-station script flies a mission with a geofence, as one would against PX4 SITL.

udpin:0.0.0.0:14550, wait_heartbeat, PARAM_SET (typed), MISSION_ITEM_INT upload of a mission and
a fence (circle and polygon exclusions), download and compare, arm, MISSION_START, every
MISSION_ITEM_REACHED, RTL, landing and disarm. The vehicle's own SIM_STATE ground truth is the
judge: it must really have passed every waypoint, kept out of the fence, flown at the commanded
cruise speed and climbed to the commanded return altitude.
"""

import math

from mavhelpers import (FENCE, GPS_MARGIN_H_M, MISSION, M, MAV_FRAME_GLOBAL_INT,
                        MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, Item, Link, check_waypoints_passed,
                        compare_items, deg_e7, polygon_clearance, truth_ne, LinkTimeout)
import pytest

CRUISE = 7.0          # MPC_XY_CRUISE we set (default 5)
RTL_ALT = 30.0        # RTL_RETURN_ALT we set (default 60)
TAKEOFF_ALT = 20.0
# Local (north, east, alt above home, acceptance radius) of the waypoints: a square south-west
# of home, away from the scenario's obstacles (all north of home) and inside its area.
WAYPOINTS = [(-60.0, 0.0, 25.0, 3.0), (-60.0, -80.0, 30.0, 0.0), (0.0, -80.0, 25.0, 4.0)]
FENCE_CIRCLE = (-30.0, -40.0, 10.0)  # centre north, east, radius: inside the square, clear of it
FENCE_POLYGON = [(20.0, -130.0), (20.0, -110.0), (35.0, -110.0), (35.0, -130.0)]


def build_mission(home):
    items = [Item(M.MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                  (0.0, 0.0, 0.0, math.nan), deg_e7(home.lat), deg_e7(home.lon), TAKEOFF_ALT)]
    for n, e, alt, acc in WAYPOINTS:
        lat, lon = home.to_latlon(n, e)
        items.append(Item(M.MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                          (0.0, acc, 0.0, math.nan), deg_e7(lat), deg_e7(lon), alt))
    items[0].current = 1
    return items


def build_fence(home):
    n, e, r = FENCE_CIRCLE
    lat, lon = home.to_latlon(n, e)
    fence = [Item(5004, MAV_FRAME_GLOBAL_INT, (r, 0.0, 0.0, 0.0), deg_e7(lat), deg_e7(lon), 0.0,
                  mission_type=FENCE)]
    for n, e in FENCE_POLYGON:
        lat, lon = home.to_latlon(n, e)
        fence.append(Item(5002, MAV_FRAME_GLOBAL_INT, (float(len(FENCE_POLYGON)), 0.0, 0.0, 0.0),
                          deg_e7(lat), deg_e7(lon), 0.0, mission_type=FENCE))
    return fence


@pytest.mark.timeout_s(300)
def test_pymavlink_mission_fence_rtl(vehicle):
    link = Link("udpin:0.0.0.0:14550")
    try:
        _fly(link, vehicle)
    finally:
        link.close()


def _fly(link, vehicle):
    hb = link.heartbeat
    assert hb is not None, "no HEARTBEAT from sysid 1 compid 1"
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4), \
        f"HEARTBEAT type/autopilot {hb.type}/{hb.autopilot}, expected 2/12"
    assert not link.armed(), "vehicle armed at start"
    assert link.first_frame_magic == 0xFD, "vehicle does not send MAVLink 2"

    # Ground truth at 20 Hz (simulation time) for the judge.
    link.set_message_interval(M.MAVLINK_MSG_ID_SIM_STATE, 20)
    home = link.home()
    assert abs(home.lat - 47.397742) < 1e-6 and abs(home.lon - 8.545594) < 1e-6, \
        f"HOME_POSITION {home}, expected default.plan's plannedHomePosition 47.397742, 8.545594"
    assert abs(home.alt - 488.0) < 0.5, f"HOME_POSITION altitude {home.alt}, expected 488 m"

    # Parameters, with the type PX4 uses (REAL32 floats; INT32 carried bytewise).
    for name, value in (("MPC_XY_CRUISE", CRUISE), ("RTL_RETURN_ALT", RTL_ALT),
                        ("MIS_TAKEOFF_ALT", TAKEOFF_ALT)):
        got, ptype = link.param_set(name, value, M.MAV_PARAM_TYPE_REAL32)
        assert ptype == M.MAV_PARAM_TYPE_REAL32 and got == pytest.approx(value), \
            f"PARAM_VALUE echo of {name}: {got} type {ptype}, expected {value} type 9"
    got, ptype = link.param_set("SYS_FAILURE_EN", 1, M.MAV_PARAM_TYPE_INT32)
    assert (got, ptype) == (1, M.MAV_PARAM_TYPE_INT32), \
        f"PARAM_VALUE echo of SYS_FAILURE_EN: {got} type {ptype}, expected 1 type 6 (INT32)"
    acc_default, ptype = link.param_get("NAV_ACC_RAD")
    assert ptype == M.MAV_PARAM_TYPE_REAL32 and 0 < acc_default < 20, (acc_default, ptype)

    # Mission and fence upload, then download both and compare.
    mission, fence = build_mission(home), build_fence(home)
    ack = link.upload_ok(mission, MISSION)
    assert all(t == "MISSION_REQUEST_INT" for t, _ in link.requests), \
        f"vehicle requested {link.requests}; PX4 asks MISSION_REQUEST_INT of an ITEM_INT client"
    link.upload_ok(fence, FENCE)
    diffs = compare_items(mission, link.download(MISSION), "mission")
    diffs += compare_items(fence, link.download(FENCE), "fence")
    assert not diffs, "downloaded items differ from the uploaded ones:\n" + "\n".join(diffs)

    # Arm (pymavlink's helper) once the pre-arm checks pass, MISSION_START (pymavlink's
    # set_mode_auto).
    link.wait_armable()
    link.m.arducopter_arm()
    ack = link._ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 2.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED, f"ARM: result {ack.result}"
    link.wait_armed(True, 5.0)
    link.m.set_mode_auto()
    ack = link._ack(M.MAV_CMD_MISSION_START, 2.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED, f"MISSION_START: result {ack.result}"
    link.wait_mode("AUTO.MISSION", 5.0)
    t_start = len(link.truth)

    last = len(mission) - 1
    sim_s = 150.0  # generous for ~60 s of flight
    link.wait_reached(last, sim_s / vehicle.speed + 20)
    seqs = [r.seq for r in link.reached]
    assert sorted(set(seqs)) == list(range(len(mission))), \
        f"MISSION_ITEM_REACHED seqs {seqs}, expected every item 0..{last}"
    firsts = [seqs.index(s) for s in range(len(mission))]
    assert firsts == sorted(firsts), f"MISSION_ITEM_REACHED out of order: {seqs}"
    # MISSION_CURRENT (1 Hz): the last item, the mission's size, MISSION_STATE_COMPLETE (5).
    want = (last, len(mission), 5)
    try:
        link.recv("MISSION_CURRENT", lambda c: (c.seq, c.total, c.mission_state) == want, 3.0)
    except LinkTimeout:
        mc = link.last.get("MISSION_CURRENT")
        got = (mc.seq, mc.total, mc.mission_state) if mc else None
        pytest.fail(f"MISSION_CURRENT (seq, total, mission_state) after the last item: {got}, "
                    f"expected {want}")
    t_mission_end = len(link.truth)

    # RTL (pymavlink's set_mode_rtl sends MAV_CMD_NAV_RETURN_TO_LAUNCH).
    link.m.set_mode_rtl()
    ack = link._ack(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 2.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED, f"RTL: result {ack.result}"
    link.wait_mode("AUTO.RTL", 5.0)
    t_rtl = len(link.truth)
    auto_disarmed = link.wait_landed_disarmed(200.0 / vehicle.speed + 30)
    print(f"disarmed by itself after landing: {auto_disarmed}")
    link.pump(0.5)

    # -- the judge: SIM_STATE ground truth
    truth = link.truth
    assert len(truth) > 100, f"only {len(truth)} SIM_STATE messages"
    t0 = truth[0]
    assert t0.lat != 0 and abs(t0.alt - home.alt) < 1.0, \
        f"first SIM_STATE {t0} is not on the ground at home {home}"
    problems = check_waypoints_passed(home, truth, link.reached,
                                      [(i, it) for i, it in enumerate(mission) if i > 0],
                                      acc_default)
    assert not problems, "truth vs. waypoints:\n" + "\n".join(problems)

    # Takeoff reached its altitude.
    top = max(t.alt - home.alt for t in truth[t_start:t_mission_end])
    assert top > TAKEOFF_ALT - 1.0, f"truth never climbed near the takeoff altitude: {top:.1f} m"

    # Never inside the fence exclusions.
    cn, ce, r = FENCE_CIRCLE
    poly = FENCE_POLYGON
    for t in truth:
        n, e = truth_ne(home, t)
        assert math.hypot(n - cn, e - ce) > r, f"truth {n:.1f},{e:.1f} inside the fence circle"
        assert polygon_clearance((n, e), poly) > 0, f"truth {n:.1f},{e:.1f} in the fence polygon"

    # Cruise speed MPC_XY_CRUISE took effect (the default would give 5 m/s).
    vmax = max(math.hypot(t.vn, t.ve) for t in truth[t_start:t_mission_end])
    print(f"max horizontal truth speed in the mission: {vmax:.2f} m/s")
    assert 0.8 * CRUISE <= vmax <= 1.2 * CRUISE + 0.5, \
        f"max horizontal truth speed in the mission {vmax:.2f} m/s, MPC_XY_CRUISE {CRUISE}"

    # RTL climbed to RTL_RETURN_ALT (the last waypoint is lower), came home and landed there.
    rtl_top = max(t.alt - home.alt for t in truth[t_rtl:])
    print(f"RTL peak altitude {rtl_top:.1f} m; landed {math.hypot(*truth_ne(home, truth[-1])):.2f} m from home")
    assert RTL_ALT - 2.5 <= rtl_top <= RTL_ALT + 5.0, \
        f"RTL peak altitude {rtl_top:.1f} m above home, RTL_RETURN_ALT {RTL_ALT}"
    end = truth[-1]
    n, e = truth_ne(home, end)
    assert math.hypot(n, e) <= 2.0 + GPS_MARGIN_H_M, f"landed {math.hypot(n, e):.1f} m from home"
    assert abs(end.alt - home.alt) < 1.0, f"final truth altitude {end.alt - home.alt:.2f} m"
    assert math.hypot(end.vn, end.ve) < 0.3 and abs(end.vd) < 0.3, f"still moving: {end}"
    assert not link.armed()
