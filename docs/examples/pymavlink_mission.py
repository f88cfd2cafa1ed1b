# Take-off, two waypoints and a landing south of home, flown with pymavlink.
# Needs `rcaapf sim` running; listens on its GCS link (argument: another URL).
import math
import sys

from pymavlink import mavutil

M = mavutil.mavlink
ALT_M = 20.0                                           # above home
LEGS_NE_M = [(-50.0, 0.0), (-50.0, -50.0), (0.0, -50.0)]  # metres N, E of home; last: land

m = mavutil.mavlink_connection(sys.argv[1] if len(sys.argv) > 1 else "udpin:0.0.0.0:14550")
if m.wait_heartbeat(timeout=30) is None:
    sys.exit("no heartbeat: is `rcaapf sim` running?")
home = m.recv_match(type="HOME_POSITION", blocking=True, timeout=10)
m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=60)  # it knows where it is


def at(north_m, east_m):  # degE7 of a point near home (flat earth)
    lat = home.latitude * 1e-7 + math.degrees(north_m / 6378137.0)
    lon = home.longitude * 1e-7 + math.degrees(
        east_m / (6378137.0 * math.cos(math.radians(lat))))
    return round(lat * 1e7), round(lon * 1e7)


items = [(M.MAV_CMD_NAV_TAKEOFF, (home.latitude, home.longitude), ALT_M)]
items += [(M.MAV_CMD_NAV_WAYPOINT, at(n, e), ALT_M) for n, e in LEGS_NE_M[:-1]]
items += [(M.MAV_CMD_NAV_LAND, at(*LEGS_NE_M[-1]), 0.0)]
m.mav.mission_count_send(m.target_system, m.target_component, len(items))
while True:  # the mission protocol: the vehicle asks for each item, then ACKs the list
    msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5)
    if msg is None or msg.get_type() == "MISSION_ACK":
        break
    cmd, (x, y), z = items[msg.seq]
    m.mav.mission_item_int_send(m.target_system, m.target_component, msg.seq,
                                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1,
                                0, 0, 0, math.nan, x, y, z)
if msg is None or msg.type != M.MAV_MISSION_ACCEPTED:
    sys.exit(f"mission upload failed: {msg}")
print(f"mission uploaded: {len(items)} items")

for cmd, param1 in ((M.MAV_CMD_COMPONENT_ARM_DISARM, 1), (M.MAV_CMD_MISSION_START, 0)):
    m.mav.command_long_send(m.target_system, m.target_component, cmd, 0, param1, 0, 0, 0, 0, 0, 0)
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
    if ack is None or ack.result != M.MAV_RESULT_ACCEPTED:
        sys.exit(f"command {cmd} refused: {ack}")
print("armed, mission started")

armed = True
while armed:  # progress until the vehicle disarms after the landing
    msg = m.recv_match(type=["MISSION_ITEM_REACHED", "STATUSTEXT", "HEARTBEAT"],
                       blocking=True, timeout=30)
    if msg is None:
        sys.exit("telemetry stopped")
    if msg.get_type() == "MISSION_ITEM_REACHED":
        print(f"reached item {msg.seq} of {len(items)}")
    elif msg.get_type() == "STATUSTEXT":
        print(f"vehicle: {msg.text}")
    elif msg.get_srcComponent() == 1:
        armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
print("landed and disarmed")
