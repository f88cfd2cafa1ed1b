"""A MAVSDK-Python 4.x script (the native `mavsdk` package, asyncio API) flies the vehicle.

Connects like an offboard API client of PX4 SITL (udpin://0.0.0.0:14540), waits for health all
ok, arms, takes off to MIS_TAKEOFF_ALT, uploads a MissionRaw mission and geofence, runs the
mission to the end, injects a GPS failure (off) and sees global position health go false, lands,
and clears the failure. MAVSDK's timeouts are wall-clock; the vehicle runs at a speed factor.
"""

import asyncio
import math

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.failure import FailureAsync, FailureType, FailureUnit
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync, FlightMode
from mavsdk.autopilot import Autopilot

from mavhelpers import Home, deg_e7

TAKEOFF_ALT = 15.0
SPEED_ITEM = 8.0  # DO_CHANGE_SPEED in the mission (MPC_XY_CRUISE default 5)
# (north, east) of the waypoints, 20 m above home, south-west of home.
WAYPOINTS = [(-70.0, -20.0), (-70.0, -100.0), (-20.0, -100.0)]
FENCE_CIRCLE = (-30.0, 60.0, 8.0)


async def until(what, pred, timeout, poll=0.1):
    """Polls an async predicate until it is true; fails with `what` after `timeout` wall s."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    last = None
    while loop.time() < deadline:
        last = await pred()
        if last is True:
            return
        await asyncio.sleep(poll)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what} (last: {last})")


def raw_items(home):
    items = [MissionItem(seq=0, frame=2, command=178, current=1, autocontinue=1,
                         param1=1.0, param2=SPEED_ITEM, param3=-1.0, param4=0.0,
                         x=0, y=0, z=0.0, mission_type=0)]
    for n, e in WAYPOINTS:
        lat, lon = home.to_latlon(n, e)
        items.append(MissionItem(seq=len(items), frame=6, command=16, current=0, autocontinue=1,
                                 param1=0.0, param2=0.0, param3=0.0, param4=math.nan,
                                 x=deg_e7(lat), y=deg_e7(lon), z=20.0, mission_type=0))
    return items


def fence_items(home):
    n, e, r = FENCE_CIRCLE
    lat, lon = home.to_latlon(n, e)
    return [MissionItem(seq=0, frame=5, command=5004, current=0, autocontinue=1, param1=r,
                        param2=0.0, param3=0.0, param4=0.0, x=deg_e7(lat), y=deg_e7(lon), z=0.0,
                        mission_type=1)]


@pytest.mark.timeout_s(300)
def test_mavsdk_takeoff_mission_gps_failure_land(vehicle):
    asyncio.run(asyncio.wait_for(_script(vehicle), timeout=270))


async def _script(vehicle):
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection("udpin://0.0.0.0:14540")
        drone = await mavsdk.first_autopilot(timeout_s=15.0)
        assert drone is not None, "MAVSDK found no autopilot on udpin://0.0.0.0:14540 in 15 s"
        await _fly(drone, vehicle)
    finally:
        mavsdk.destroy()


async def _fly(drone, vehicle):
    speed = vehicle.speed
    assert await drone.get_system_id() == 1
    assert await drone.autopilot_type() == Autopilot.PX4, await drone.autopilot_type()
    assert 1 in await drone.component_ids()

    telemetry = TelemetryAsync(drone)
    action = ActionAsync(drone)
    mission = MissionRawAsync(drone)
    failure = FailureAsync(drone)
    param = ParamAsync(drone)

    async def health_all_ok():
        ok = await telemetry.health_all_ok()
        return True if ok else str(await telemetry.health())
    await until("telemetry health_all_ok", health_all_ok, 30)

    home_pos = await telemetry.home()
    home = Home(home_pos.latitude_deg, home_pos.longitude_deg, home_pos.absolute_altitude_m)
    assert abs(home.lat - 47.397742) < 1e-5 and abs(home.lon - 8.545594) < 1e-5, home

    assert await param.get_param_int("SYS_FAILURE_EN") == 1
    await action.set_takeoff_altitude(TAKEOFF_ALT)
    assert await action.get_takeoff_altitude() == pytest.approx(TAKEOFF_ALT)

    # Geofence and mission via MissionRaw (MISSION_ITEM_INT), downloaded back.
    await mission.upload_geofence(fence_items(home))
    fence = await mission.download_geofence()
    assert [(f.command, f.x, f.y) for f in fence] == \
        [(f.command, f.x, f.y) for f in fence_items(home)], [str(f) for f in fence]
    assert fence[0].param1 == pytest.approx(FENCE_CIRCLE[2])
    items = raw_items(home)
    await mission.upload_mission(items)
    got = await mission.download_mission()
    assert [(i.command, i.x, i.y) for i in got] == [(i.command, i.x, i.y) for i in items], \
        [str(i) for i in got]

    await action.arm()
    await until("armed", telemetry.armed, 5)
    await action.takeoff()
    async def at_takeoff_alt():
        p = await telemetry.position()
        return True if p.relative_altitude_m > TAKEOFF_ALT - 1.0 else p.relative_altitude_m
    await until(f"relative altitude > {TAKEOFF_ALT - 1} m", at_takeoff_alt, 60 / speed + 30)
    assert await telemetry.in_air()
    # The takeoff ends in hold at MIS_TAKEOFF_ALT (not at the default 2.5 m, not climbing on).
    await asyncio.sleep(15 / speed)
    alt = (await telemetry.position()).relative_altitude_m
    assert abs(alt - TAKEOFF_ALT) < 2.0, f"after takeoff: {alt:.1f} m, MIS_TAKEOFF_ALT {TAKEOFF_ALT}"

    # Mission: progress to finished.
    progress = []
    vmax = 0.0

    async def watch():
        async for p in mission.subscribe_mission_progress():
            progress.append((p.current, p.total))

    async def watch_speed():
        nonlocal vmax
        async for v in telemetry.subscribe_velocity_ned():
            vmax = max(vmax, math.hypot(v.north_m_s, v.east_m_s))

    tasks = [asyncio.create_task(watch()), asyncio.create_task(watch_speed())]
    try:
        await mission.start_mission()
        await until("flight mode MISSION",
                    lambda: _is(telemetry.flight_mode(), FlightMode.MISSION), 5)

        async def finished():
            return True if await mission.is_mission_finished() else progress[-1:]
        await until("mission finished", finished, 150 / speed + 30, poll=0.2)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    assert progress and progress[-1] == (len(items), len(items)), \
        f"mission progress {progress}, expected to end at ({len(items)}, {len(items)})"
    assert [c for c, _ in progress] == sorted(c for c, _ in progress), progress
    # DO_CHANGE_SPEED took effect (MPC_XY_CRUISE is 5 m/s).
    assert SPEED_ITEM * 0.8 <= vmax <= SPEED_ITEM * 1.2 + 0.5, \
        f"max estimated horizontal speed {vmax:.2f} m/s, DO_CHANGE_SPEED {SPEED_ITEM}"
    p = await telemetry.position()
    n, e = home.to_ne(p.latitude_deg, p.longitude_deg)
    wn, we = WAYPOINTS[-1]
    assert math.hypot(n - wn, e - we) < 5.0, f"finished at {n:.1f},{e:.1f}, not at {wn},{we}"

    # GPS failure: global position health goes false.
    assert (await telemetry.health()).is_global_position_ok
    await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)

    async def global_bad():
        h = await telemetry.health()
        return True if not h.is_global_position_ok else str(h)
    await until("health.is_global_position_ok false after GPS off", global_bad, 10)
    try:
        await action.land()
    except ActionError as e:  # PX4 may refuse Land without a position (it descends anyway)
        print(f"action.land() after GPS off: {e}")
    # Land, or PX4's no-position Descend failsafe, which PX4 reports as AUTO.LAND too. Checked
    # softly, so that the landing is still flown and judged.
    problems = []
    try:
        await until("flight mode LAND (PX4 reports its no-position Descend failsafe as AUTO.LAND)",
                    lambda: _is(telemetry.flight_mode(), FlightMode.LAND), 5)
    except pytest.fail.Exception as e:
        problems.append(str(e))

    async def on_ground():
        assert vehicle.alive(), f"the vehicle exited while landing without GPS:\n{vehicle.tail(5)}"
        return True if not await telemetry.in_air() else await telemetry.landed_state()
    await until("landed (in_air false)", on_ground, 120 / speed + 30, poll=0.2)

    async def disarmed():
        return True if not await telemetry.armed() else "armed"
    try:
        await until("auto-disarm after landing", disarmed, 10)
    except pytest.fail.Exception:
        await action.disarm()
        await until("disarmed", disarmed, 5)

    # Clearing the failure brings global position back.
    await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)

    async def global_ok():
        h = await telemetry.health()
        return True if h.is_global_position_ok else str(h)
    await until("health.is_global_position_ok true after GPS ok", global_ok, 60 / speed + 15)
    assert not problems, "\n".join(problems)


async def _is(value_coro, want):
    v = await value_coro
    return True if v == want else v
