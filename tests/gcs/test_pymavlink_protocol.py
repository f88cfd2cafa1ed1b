"""What pymavlink scripts rely on besides missions: identity, time, parameters, commands.

Heartbeat identity and PX4 modes, simulation-time timestamps at a speed factor, the parameter
protocol (list, typed read, set, INT32 bytewise, a wrong-typed set ignored), honest COMMAND_ACKs
(UNSUPPORTED, DENIED), capabilities, GPS failure injection gated by SYS_FAILURE_EN and seen in
SYS_STATUS, and a flight by commands alone: takeoff with NaN params to MIS_TAKEOFF_ALT,
DO_REPOSITION, DO_CHANGE_SPEED, loiter, LAND.
"""

import math
import time

import pytest

from mavhelpers import (GPS_MARGIN_H_M, M, MAV_RESULT, PX4_MODE, Link, LinkTimeout, deg_e7,
                        truth_ne)

REQUIRED_PARAMS = {"MIS_TAKEOFF_ALT": 9, "RTL_RETURN_ALT": 9, "MPC_XY_CRUISE": 9,
                   "SYS_FAILURE_EN": 6, "EKF2_GPS_CTRL": 6, "EKF2_EV_CTRL": 6, "NAV_ACC_RAD": 9,
                   "MPC_XY_P": 9, "MC_ROLLRATE_P": 9}
GPS_BIT = M.MAV_SYS_STATUS_SENSOR_GPS


@pytest.fixture
def link(vehicle):
    lk = Link("udpin:0.0.0.0:14550")
    yield lk
    lk.close()


def test_heartbeat_identity_and_sim_time(link, vehicle):
    hb = link.heartbeat
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, f"base_mode {hb.base_mode}"
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY, f"system_status {hb.system_status}"
    assert hb.custom_mode in (65536, 131072, 196608, 50593792, 67371008), \
        f"custom_mode {hb.custom_mode} is not a PX4 ground mode"
    assert link.m.mavlink20(), "pymavlink did not switch to MAVLink 2"
    # pymavlink decodes the PX4 mode by name.
    assert link.m.flightmode in ("MANUAL", "ALTCTL", "POSCTL", "LOITER", "MISSION"), \
        link.m.flightmode

    # Timestamps are simulation time: at --speed N they advance N times faster than the wall.
    a = link.recv("ATTITUDE", timeout=3.0)
    st = link.recv("SYSTEM_TIME", timeout=5.0)
    w0 = time.monotonic()
    link.pump(2.0)
    b = link.recv("ATTITUDE", timeout=3.0)
    st2 = link.recv("SYSTEM_TIME", timeout=5.0)
    wall = time.monotonic() - w0
    rate = (b.time_boot_ms - a.time_boot_ms) / 1000.0 / wall
    assert 0.6 * vehicle.speed <= rate <= 1.4 * vehicle.speed, \
        f"ATTITUDE.time_boot_ms advances {rate:.2f}x wall time at --speed {vehicle.speed}"
    srate = (st2.time_boot_ms - st.time_boot_ms) / 1000.0 / wall
    assert 0.5 * vehicle.speed <= srate <= 1.5 * vehicle.speed, \
        f"SYSTEM_TIME.time_boot_ms advances {srate:.2f}x wall time at --speed {vehicle.speed}"
    # Heartbeats at 1 Hz of simulation time.
    n = len([t for t in link.heartbeat_wall if t >= w0])
    assert 0.5 * vehicle.speed * wall <= n <= 1.6 * vehicle.speed * wall + 1, \
        f"{n} heartbeats in {wall:.1f} s wall at --speed {vehicle.speed}"
    for t in ("SYS_STATUS", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "GPS_RAW_INT",
              "HOME_POSITION", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ALTITUDE",
              "BATTERY_STATUS", "MISSION_CURRENT", "HIGHRES_IMU"):
        assert link.counts.get(t, 0) > 0, f"no {t} in {wall:.1f} s (got {sorted(link.counts)})"
    gps = link.last["GPS_RAW_INT"]
    assert gps.fix_type >= 3 and gps.satellites_visible > 0, gps
    ss = link.last["SYS_STATUS"]
    assert ss.onboard_control_sensors_health & GPS_BIT, f"SYS_STATUS GPS unhealthy: {ss}"
    es = link.last["EXTENDED_SYS_STATE"]
    assert es.landed_state == M.MAV_LANDED_STATE_ON_GROUND, es


def test_parameters(link):
    link.m.mav.param_request_list_send(link.ts, link.tc)
    seen = {}
    count = None
    deadline = time.monotonic() + 15.0
    while count is None or len(seen) < count:
        assert time.monotonic() < deadline, f"PARAM_REQUEST_LIST: {len(seen)} of {count} in 15 s"
        try:
            pv = link.recv("PARAM_VALUE", timeout=2.0)
        except LinkTimeout:
            break
        count = pv.param_count
        seen[pv.param_index] = pv
    assert count is not None and len(seen) == count, f"{len(seen)} PARAM_VALUEs of {count}"
    assert sorted(seen) == list(range(count)), "param_index does not cover 0..count-1"
    by_name = {pv.param_id: pv for pv in seen.values()}
    assert len(by_name) == count, "duplicate parameter names"
    for name, ptype in REQUIRED_PARAMS.items():
        assert name in by_name, f"{name} missing from the parameter list"
        assert by_name[name].param_type == ptype, \
            f"{name}: param_type {by_name[name].param_type}, expected {ptype}"
    # Reads by name and by index, INT32 bytewise.
    assert link.param_get("SYS_FAILURE_EN") == (1, 6)
    assert link.param_get("MIS_TAKEOFF_ALT") == (pytest.approx(2.5), 9)
    idx = by_name["MPC_XY_CRUISE"].param_index
    link.m.mav.param_request_read_send(link.ts, link.tc, b"", idx)
    pv = link.recv("PARAM_VALUE", lambda p: p.param_index == idx, 2.0, "PARAM_VALUE by index")
    assert pv.param_id == "MPC_XY_CRUISE"
    # Set and read back; INT32 set bytewise.
    assert link.param_set("MIS_TAKEOFF_ALT", 12.5, 9) == (pytest.approx(12.5), 9)
    assert link.param_get("MIS_TAKEOFF_ALT") == (pytest.approx(12.5), 9)
    assert link.param_set("EKF2_GPS_CTRL", 5, 6) == (5, 6)
    assert link.param_get("EKF2_GPS_CTRL") == (5, 6)
    assert link.param_set("EKF2_GPS_CTRL", 7, 6) == (7, 6)
    # PX4 ignores a PARAM_SET whose type does not match (pymavlink's default type is REAL32):
    # the value must not change (a PARAM_VALUE with the unchanged value is fine).
    link.m.param_set_send("SYS_FAILURE_EN", 0.0)  # type 9 for an INT32 parameter
    link.pump(0.5)
    assert link.param_get("SYS_FAILURE_EN") == (1, 6), "a REAL32 PARAM_SET changed an INT32 param"
    # An unknown name gets no PARAM_VALUE (PX4 stays silent), and certainly not another one's.
    link.m.mav.param_request_read_send(link.ts, link.tc, b"NO_SUCH_PARAM", -1)
    with pytest.raises(LinkTimeout):
        pv = link.recv("PARAM_VALUE", None, 1.0)
        pytest.fail(f"PARAM_REQUEST_READ NO_SUCH_PARAM answered with PARAM_VALUE {pv.param_id}")


def test_command_acks(link):
    ack = link.command(31010, (1, 2, 3))
    assert ack.result == M.MAV_RESULT_UNSUPPORTED, \
        f"unknown command 31010: result {ack.result} ({MAV_RESULT.get(ack.result)}), expected 3"
    assert ack.target_system in (255, 0), f"ACK target_system {ack.target_system}"
    caps = link.request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
    for bit in (4, 8, 8192, 16384, 32768):
        assert caps.capabilities & bit, f"capabilities {caps.capabilities:#x} lack bit {bit}"
    link.command_ok(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), "REQUEST_AUTOPILOT_CAPABILITIES")
    link.recv("AUTOPILOT_VERSION", timeout=3.0)
    # COMMAND_INT for REQUEST_MESSAGE too.
    ack = link.command_int(M.MAV_CMD_REQUEST_MESSAGE, 0, (M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0))
    assert ack.result == M.MAV_RESULT_ACCEPTED, ack
    # DO_SET_MODE to an unknown PX4 main mode is not accepted.
    ack = link.command(M.MAV_CMD_DO_SET_MODE, (1, 99, 0))
    assert ack.result != M.MAV_RESULT_ACCEPTED, "DO_SET_MODE main mode 99 accepted"
    # MISSION_START without a mission: DENIED (PX4 Commander).
    link.clear(0)
    ack = link.command(M.MAV_CMD_MISSION_START, (0, 0))
    assert ack.result == M.MAV_RESULT_DENIED, \
        f"MISSION_START with no mission: {ack.result} ({MAV_RESULT.get(ack.result)}), expected 2"
    assert not link.armed()


def test_gps_failure_injection(link, vehicle):
    inject = lambda ftype: link.command(M.MAV_CMD_INJECT_FAILURE, (4, ftype, 0))
    assert link.param_set("SYS_FAILURE_EN", 0, 6) == (0, 6)
    ack = inject(1)
    assert ack.result == M.MAV_RESULT_DENIED, \
        f"INJECT_FAILURE with SYS_FAILURE_EN=0: {ack.result} ({MAV_RESULT.get(ack.result)})"
    assert link.param_set("SYS_FAILURE_EN", 1, 6) == (1, 6)
    link.recv("SYS_STATUS", lambda s: s.onboard_control_sensors_health & GPS_BIT, 3.0,
              "SYS_STATUS with GPS healthy")
    # Every failure type of unit GPS is accepted; off clears the GPS health bit, ok restores it.
    for ftype in (1, 0, 2, 0, 3, 0, 4, 0, 5, 0, 6, 0, 7, 0):
        ack = inject(ftype)
        assert ack.result == M.MAV_RESULT_ACCEPTED, \
            f"INJECT_FAILURE gps type {ftype}: {ack.result} ({MAV_RESULT.get(ack.result)})"
    ack = inject(1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    link.recv("SYS_STATUS", lambda s: not s.onboard_control_sensors_health & GPS_BIT,
              30.0 / vehicle.speed + 3, "SYS_STATUS with the GPS health bit (32) cleared")
    assert inject(0).result == M.MAV_RESULT_ACCEPTED
    link.recv("SYS_STATUS", lambda s: s.onboard_control_sensors_health & GPS_BIT,
              30.0 / vehicle.speed + 3, "SYS_STATUS with the GPS health bit back")
    # Other units are not simulated: an honest UNSUPPORTED, not silence or ACCEPTED.
    ack = link.command(M.MAV_CMD_INJECT_FAILURE, (101, 1, 0))
    assert ack.result == M.MAV_RESULT_UNSUPPORTED, f"INJECT_FAILURE motor: {ack.result}"


@pytest.mark.timeout_s(240)
def test_flight_by_commands(link, vehicle):
    speed = vehicle.speed
    link.set_message_interval(M.MAVLINK_MSG_ID_SIM_STATE, 10)
    home = link.home()
    assert link.param_set("MIS_TAKEOFF_ALT", 8.0, 9)[0] == pytest.approx(8.0)
    link.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), "ARM")
    link.wait_armed(True, 5.0)
    nan = math.nan
    # Takeoff as MAVSDK sends it: every param NaN -> MIS_TAKEOFF_ALT.
    link.command_ok(M.MAV_CMD_NAV_TAKEOFF, (nan,) * 7, "TAKEOFF (NaN params)")
    link.wait_mode("AUTO.TAKEOFF", 3.0)
    link.wait(lambda: link.truth and link.truth[-1].alt - home.alt > 7.0, 40 / speed + 10,
              "truth above 7 m after takeoff")
    link.wait_mode("AUTO.LOITER", 30 / speed + 5)
    link.pump(10 / speed)
    alt = link.truth[-1].alt - home.alt
    assert abs(alt - 8.0) < 1.5, f"holding at {alt:.1f} m after takeoff, MIS_TAKEOFF_ALT 8"

    # DO_CHANGE_SPEED then DO_REPOSITION (COMMAND_INT, as MAVSDK's goto_location) 40 m south.
    link.command_ok(M.MAV_CMD_DO_CHANGE_SPEED, (1, 3.0, -1, 0), "DO_CHANGE_SPEED 3 m/s")
    lat, lon = home.to_latlon(-40.0, -10.0)
    ack = link.command_int(M.MAV_CMD_DO_REPOSITION, 6, (-1, 1, 0, nan),
                           deg_e7(lat), deg_e7(lon), 12.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED, f"DO_REPOSITION: {ack.result}"

    def there():
        if not link.truth:
            return False
        n, e = truth_ne(home, link.truth[-1])
        return math.hypot(n + 40.0, e + 10.0) < 2.0 + GPS_MARGIN_H_M
    i0 = len(link.truth)
    link.wait(there, 80 / speed + 10, "truth at the DO_REPOSITION target (-40 N, -10 E)")
    link.pump(8 / speed)
    t = link.truth[-1]
    assert abs(t.alt - home.alt - 12.0) < 2.0, f"repositioned to {t.alt - home.alt:.1f} m, not 12"
    vmax = max(math.hypot(x.vn, x.ve) for x in link.truth[i0:])
    assert vmax < 3.0 * 1.25 + 0.3, f"flew at {vmax:.1f} m/s after DO_CHANGE_SPEED 3 m/s"

    # DO_SET_MODE POSCTL and back to hold with NAV_LOITER_UNLIM (pymavlink's set_mode_loiter).
    link.m.set_mode("POSCTL")
    assert link._ack(M.MAV_CMD_DO_SET_MODE, 2.0).result == M.MAV_RESULT_ACCEPTED
    link.wait_mode("POSCTL", 3.0)
    link.m.set_mode_loiter()
    assert link._ack(M.MAV_CMD_NAV_LOITER_UNLIM, 2.0).result == M.MAV_RESULT_ACCEPTED
    link.wait_mode("AUTO.LOITER", 3.0)
    # Disarm in flight is refused (without force).
    ack = link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (0,))
    assert ack.result != M.MAV_RESULT_ACCEPTED and link.armed(), "disarmed in flight"

    link.command_ok(M.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan), "LAND")
    link.wait_mode("AUTO.LAND", 3.0)
    link.wait_landed_disarmed(60 / speed + 20)
    n, e = truth_ne(home, link.truth[-1])
    assert math.hypot(n + 40.0, e + 10.0) < 2.0 + GPS_MARGIN_H_M, f"landed at {n:.1f}, {e:.1f}"
    assert abs(link.truth[-1].alt - home.alt) < 1.0


@pytest.mark.timeout_s(240)
@pytest.mark.parametrize("command_land", [False, True], ids=["failsafe", "LAND-command"])
def test_landing_after_gps_loss(link, vehicle, command_land):
    """GPS off in a hover: PX4 fails safe into Descend (reported as AUTO.LAND), and a LAND command
    keeps it landing; it must come down where it is, be detected landed and disarm, and the
    served simulation must keep running. Without horizontal position control the only drift is
    from attitude error: 15 m allows 0.6 m/s on average over a ~25 s descent from 20 m."""
    speed = vehicle.speed
    link.set_message_interval(M.MAVLINK_MSG_ID_SIM_STATE, 10)
    home = link.home()
    link.param_set("MIS_TAKEOFF_ALT", 20.0, 9)
    link.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), "ARM")
    link.command_ok(M.MAV_CMD_NAV_TAKEOFF, (math.nan,) * 7, "TAKEOFF")
    link.wait_mode("AUTO.TAKEOFF", 3.0)
    link.wait_mode("AUTO.LOITER", 60 / speed + 10)
    assert link.truth[-1].alt - home.alt > 18.0, "takeoff ended below MIS_TAKEOFF_ALT 20 m"
    link.pump(5 / speed)
    n0, e0 = truth_ne(home, link.truth[-1])

    assert link.command(M.MAV_CMD_INJECT_FAILURE, (4, 1, 0)).result == M.MAV_RESULT_ACCEPTED
    link.recv("SYS_STATUS", lambda s: not s.onboard_control_sensors_health & GPS_BIT,
              30 / speed + 3, "SYS_STATUS GPS health bit cleared")
    if command_land:
        ack = link.command(M.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan))
        print(f"LAND after GPS off: {MAV_RESULT.get(ack.result)}")
    problems = []
    modes = set()
    t_land = time.monotonic()

    seq = []

    def down():
        modes.add(link.mode())
        if not seq or seq[-1][1] != link.mode():
            seq.append((link.boot_ms, link.mode()))
        if not vehicle.alive():
            return True
        es = link.last.get("EXTENDED_SYS_STATE")
        return (es is not None and es.landed_state == M.MAV_LANDED_STATE_ON_GROUND) \
            or not link.armed()
    try:
        link.wait(down, 120 / speed + 20, "EXTENDED_SYS_STATE ON_GROUND or disarm")
    except LinkTimeout as e:
        problems.append(f"{e} (modes {sorted(modes)}, landed_state "
                        f"{link.last['EXTENDED_SYS_STATE'].landed_state}, armed {link.armed()})")
    modes.discard("AUTO.LOITER")
    if modes - {"AUTO.LAND"}:
        problems.append(f"modes after GPS off (boot_ms, mode): {seq}; PX4 reports Land and its "
                        f"no-position Descend as AUTO.LAND ({PX4_MODE['AUTO.LAND']})")
    if not problems and vehicle.alive():
        try:
            link.wait_landed_disarmed(5.0, disarm_after=10.0)
        except (LinkTimeout, AssertionError) as e:
            problems.append(f"disarm after landing: {e}")
    if not vehicle.alive():
        t = link.truth[-1]
        n, e = truth_ne(home, t)
        problems.append(
            f"the vehicle exited {time.monotonic() - t_land:.1f} s after losing GPS "
            f"(modes {seq}, last landed_state {link.last['EXTENDED_SYS_STATE'].landed_state}, "
            f"armed {link.armed()}, last truth {n - n0:.1f} m N {e - e0:.1f} m E of the GPS-loss "
            f"point at {t.alt - home.alt:.1f} m, {math.hypot(t.vn, t.ve):.1f} m/s):\n"
            + vehicle.tail(2))
        pytest.fail("\n".join(problems))
    drift = max(math.hypot(n - n0, e - e0) for n, e in (truth_ne(home, t) for t in link.truth[-200:]))
    top_speed = max(math.hypot(t.vn, t.ve) for t in link.truth[-400:])
    # Bounds from the physics of a level descent without position: "level" is the estimated
    # attitude, off by the tilt that absorbed the accelerometer bias (b/g: 0.8 degree for this
    # seed's 0.14 m/s^2) plus gyro-only drift, so the vehicle accelerates at ~0.1-0.15 m/s^2 for
    # the ~26 s from GPS loss to touchdown: 35-50 m and 3-4 m/s at most. A vehicle that held a
    # drifting position estimate, the bug this guards against, went 38-160 m at up to 17.8 m/s.
    if drift > 50.0:
        problems.append(f"truth drifted {drift:.1f} m from where GPS was lost")
    if top_speed > 5.0:
        problems.append(f"horizontal speed reached {top_speed:.1f} m/s after GPS loss")
    alt = link.truth[-1].alt - home.alt
    if abs(alt) > 1.0:
        problems.append(f"truth altitude {alt:.1f} m at the end")
    assert not problems, "\n".join(problems)
