# Two waypoints south of home with MAVSDK-Python (`mavsdk` 4.x): arm, take off, fly, land.
# Needs `rcaapf sim` running; listens on its API link (argument: another URL).
import asyncio
import math
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

ALT_M = 20.0                                    # above home
WAYPOINTS_NE_M = [(-50.0, 0.0), (-50.0, -50.0)]  # metres N, E of home


async def until(check):
    while not await check():
        await asyncio.sleep(0.2)


async def main(url):
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await mavsdk.add_any_connection(url)
    drone = await mavsdk.first_autopilot(timeout_s=30.0)
    if drone is None:
        sys.exit("no autopilot: is `rcaapf sim` running?")
    telemetry, action, mission = TelemetryAsync(drone), ActionAsync(drone), MissionAsync(drone)

    async def armable():
        return (await telemetry.health()).is_armable
    await until(armable)
    home = await telemetry.home()
    r, lat0 = 6378137.0, home.latitude_deg
    await mission.upload_mission(MissionPlan([MissionItem(
        latitude_deg=lat0 + math.degrees(n / r), relative_altitude_m=ALT_M,
        longitude_deg=home.longitude_deg + math.degrees(e / (r * math.cos(math.radians(lat0)))),
        is_fly_through=False) for n, e in WAYPOINTS_NE_M]))
    print(f"mission uploaded: {len(WAYPOINTS_NE_M)} waypoints")

    await action.set_takeoff_altitude(ALT_M)
    await action.arm()
    await action.takeoff()
    print("armed, taking off")

    async def up():
        return (await telemetry.position()).relative_altitude_m > ALT_M - 1.0
    await until(up)
    await mission.start_mission()
    async for p in mission.subscribe_mission_progress():
        print(f"mission progress {p.current}/{p.total}")
        if p.current == p.total:
            break
    await action.land()
    print("landing")

    async def disarmed():
        return not await telemetry.armed()
    await until(disarmed)
    print("landed and disarmed")
    mavsdk.destroy()


asyncio.run(main(sys.argv[1] if len(sys.argv) > 1 else "udpin://0.0.0.0:14540"))
