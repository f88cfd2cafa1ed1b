"""A QGroundControl .plan from mission_plans/ uploaded by a pymavlink script and flown.

The script reads the .plan JSON the way QGroundControl's format defines it (mission SimpleItems,
geoFence circles and polygons), clears the vehicle's mission and fence, uploads both with
MISSION_ITEM_INT, downloads them back, flies the mission with MISSION_START and checks a
MISSION_ITEM_REACHED for every item, the landing, and (from SIM_STATE truth) that every waypoint
was passed and no fence exclusion was entered.
"""

import json
import math

import pytest

from conftest import PLANS
from mavhelpers import (FENCE, MISSION, M, MAV_FRAME_GLOBAL, Item, Link,
                        check_waypoints_passed, compare_items, deg_e7, fence_clearance,
                        fence_exclusions, truth_ne)


def qgc_plan_items(plan):
    """Mission and fence items of a QGC .plan (QGroundControl's own upload mapping)."""
    mission = []
    for i, it in enumerate(plan["mission"]["items"]):
        assert it["type"] == "SimpleItem", f"item {i}: {it['type']} not supported by this script"
        p = [math.nan if v is None else float(v) for v in it["params"]]
        lat, lon, alt = p[4], p[5], p[6]
        mission.append(Item(it["command"], it["frame"], tuple(p[:4]),
                            deg_e7(lat) if math.isfinite(lat) else 0,
                            deg_e7(lon) if math.isfinite(lon) else 0,
                            alt, 1 if it.get("autoContinue", True) else 0,
                            current=1 if i == 0 else 0, mission_type=MISSION))
    fence = []
    geo = plan.get("geoFence", {})
    for poly in geo.get("polygons", []):
        cmd = 5001 if poly.get("inclusion", True) else 5002
        for lat, lon in poly["polygon"]:
            fence.append(Item(cmd, MAV_FRAME_GLOBAL, (float(len(poly["polygon"])), 0, 0, 0),
                              deg_e7(lat), deg_e7(lon), 0.0, mission_type=FENCE))
    for c in geo.get("circles", []):
        cmd = 5003 if c.get("inclusion", True) else 5004
        lat, lon = c["circle"]["center"]
        fence.append(Item(cmd, MAV_FRAME_GLOBAL, (float(c["circle"]["radius"]), 0, 0, 0),
                          deg_e7(lat), deg_e7(lon), 0.0, mission_type=FENCE))
    return mission, fence


@pytest.mark.timeout_s(300)
@pytest.mark.parametrize("scenario,plan_file", [("no_fault.toml", "default.plan"),
                                                ("field_25.toml", "field_25.plan")])
def test_qgc_plan_upload_and_fly(sim, scenario, plan_file):
    vehicle = sim(scenario)
    plan = json.loads((PLANS / plan_file).read_text())
    mission, fence = qgc_plan_items(plan)
    link = Link("udpin:0.0.0.0:14550")
    try:
        _fly(link, vehicle, plan, mission, fence)
    finally:
        link.close()


def _fly(link, vehicle, plan, mission, fence):
    link.set_message_interval(M.MAVLINK_MSG_ID_SIM_STATE, 20)
    home = link.home()
    ph = plan["mission"]["plannedHomePosition"]
    assert abs(home.lat - ph[0]) < 1e-6 and abs(home.lon - ph[1]) < 1e-6, (home, ph)

    # Clear what the scenario loaded, so that what flies is what this script uploads.
    link.clear(MISSION)
    link.clear(FENCE)
    assert link.download(MISSION) == [] and link.download(FENCE) == [], "CLEAR_ALL left items"

    link.upload_ok(mission, MISSION)
    link.upload_ok(fence, FENCE)
    diffs = compare_items(mission, link.download(MISSION), "mission")
    diffs += compare_items(fence, link.download(FENCE), "fence")
    assert not diffs, "downloaded items differ from the plan:\n" + "\n".join(diffs)

    acc_default, _ = link.param_get("NAV_ACC_RAD")
    link.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), "ARM")
    link.wait_armed(True, 5.0)
    link.command_ok(M.MAV_CMD_MISSION_START, (0, 0), "MISSION_START")
    link.wait_mode("AUTO.MISSION", 5.0)

    # ~190 s of flight for these plans (headless runs); the last item is NAV_LAND.
    last = len(mission) - 1
    link.wait_reached(last, 400.0 / vehicle.speed + 30)
    seqs = [r.seq for r in link.reached]
    assert sorted(set(seqs)) == list(range(len(mission))), \
        f"MISSION_ITEM_REACHED seqs {seqs}, expected every item 0..{last}"
    link.wait_landed_disarmed(60.0 / vehicle.speed + 20)
    link.pump(0.3)

    truth = link.truth
    wps = [(i, it) for i, it in enumerate(mission) if it.command == M.MAV_CMD_NAV_WAYPOINT]
    problems = check_waypoints_passed(home, truth, link.reached, wps, acc_default)
    assert not problems, "truth vs. waypoints:\n" + "\n".join(problems)

    # Landed at the NAV_LAND item's position.
    land = mission[last]
    assert land.command == M.MAV_CMD_NAV_LAND
    n, e = truth_ne(home, truth[-1])
    ln, le = home.to_ne(land.lat, land.lon)
    assert math.hypot(n - ln, e - le) < 2.0 + 5.0, f"landed {math.hypot(n - ln, e - le):.1f} m off"
    assert abs(truth[-1].alt - home.alt) < 1.0

    # Kept out of every fence exclusion (the plan's obstacles), with the vehicle's radius.
    circles, polys = fence_exclusions(home, fence)
    clearance = min(fence_clearance(circles, polys, truth_ne(home, t)) for t in truth)
    assert clearance > 0.3, f"truth came {clearance:.2f} m from a fence exclusion (radius 0.3 m)"
