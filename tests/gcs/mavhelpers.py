"""pymavlink helpers for the ground-station tests: the things a GCS script does by hand.

A `Link` wraps `mavutil.mavlink_connection` and keeps listening while a test waits for something,
so it records the vehicle's ground truth (SIM_STATE), MISSION_ITEM_REACHED, STATUSTEXT and the
latest message of each type all along. Every wait has a timeout and fails with what it waited for.
"""

import math
import socket
import struct
import time
from dataclasses import dataclass
from typing import Optional

from pymavlink import mavutil

M = mavutil.mavlink  # constants (the same in v1 and v2)

VEHICLE_SYSID, VEHICLE_COMPID = 1, 1

# PX4 custom_mode = main << 16 | sub << 24 (MAVLINK-VEHICLE.md, section 1).
PX4_MODE = {
    "MANUAL": 65536, "ALTCTL": 131072, "POSCTL": 196608, "OFFBOARD": 393216,
    "AUTO.TAKEOFF": 33816576, "AUTO.LOITER": 50593792, "AUTO.MISSION": 67371008,
    "AUTO.RTL": 84148224, "AUTO.LAND": 100925440,
}
PX4_MODE_NAME = {v: k for k, v in PX4_MODE.items()}

MAV_RESULT = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
              4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
MAV_MISSION_RESULT = {0: "ACCEPTED", 1: "ERROR", 2: "UNSUPPORTED_FRAME", 3: "UNSUPPORTED",
                      4: "NO_SPACE", 5: "INVALID", 6: "INVALID_PARAM1", 7: "INVALID_PARAM2",
                      8: "INVALID_PARAM3", 9: "INVALID_PARAM4", 10: "INVALID_PARAM5_X",
                      11: "INVALID_PARAM6_Y", 12: "INVALID_PARAM7", 13: "INVALID_SEQUENCE",
                      14: "DENIED", 15: "OPERATION_CANCELLED"}

MISSION, FENCE, RALLY = 0, 1, 2
MAV_FRAME_GLOBAL, MAV_FRAME_MISSION, MAV_FRAME_GLOBAL_RELATIVE_ALT = 0, 2, 3
MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6

# Horizontal and vertical margins for judging the truth against waypoints: the vehicle decides it
# reached a waypoint from its estimate, which errs by the GPS error (u-blox M8 class, 1.5 m
# Gauss-Markov per axis plus 0.3 m white, filtered; the headless runs show at most ~3.6 m).
GPS_MARGIN_H_M = 5.0
GPS_MARGIN_V_M = 4.0

EARTH_A = 6378137.0
EARTH_E2 = 6.69437999014e-3


def mode_name(custom_mode):
    return PX4_MODE_NAME.get(custom_mode, f"custom_mode {custom_mode}")


# ---------------------------------------------------------------- geodesy (flat earth at home)

@dataclass
class Home:
    lat: float
    lon: float
    alt: float  # AMSL (m)

    def radii(self):
        s = math.sin(math.radians(self.lat))
        w = math.sqrt(1 - EARTH_E2 * s * s)
        r_n = EARTH_A / w                    # prime vertical
        r_m = EARTH_A * (1 - EARTH_E2) / w ** 3  # meridian
        return r_m, r_n

    def to_ne(self, lat, lon):
        r_m, r_n = self.radii()
        return (math.radians(lat - self.lat) * r_m,
                math.radians(lon - self.lon) * r_n * math.cos(math.radians(self.lat)))

    def to_latlon(self, north, east):
        r_m, r_n = self.radii()
        return (self.lat + math.degrees(north / r_m),
                self.lon + math.degrees(east / (r_n * math.cos(math.radians(self.lat)))))


def seg_point_dist(a, b, p):
    """Distance from point p to segment ab (2-D tuples)."""
    ax, ay = a
    bx, by = b
    px, py = p
    dx, dy = bx - ax, by - ay
    d2 = dx * dx + dy * dy
    t = 0.0 if d2 == 0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / d2))
    return math.hypot(ax + t * dx - px, ay + t * dy - py), t


def point_in_polygon(p, poly):
    x, y = p
    inside = False
    for i in range(len(poly)):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % len(poly)]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def polygon_clearance(p, poly):
    """Signed distance from p to the polygon's boundary: negative inside."""
    d = min(seg_point_dist(poly[i], poly[(i + 1) % len(poly)], p)[0] for i in range(len(poly)))
    return -d if point_in_polygon(p, poly) else d


# ---------------------------------------------------------------- truth

@dataclass
class Truth:
    """One SIM_STATE: ground truth from the simulator."""
    lat: float
    lon: float
    alt: float  # AMSL (m)
    vn: float
    ve: float
    vd: float
    boot_ms: Optional[int]  # latest time_boot_ms seen before it (sim time)
    wall: float


@dataclass
class Reached:
    seq: int
    truth_index: int  # len(link.truth) when it arrived
    wall: float


# ---------------------------------------------------------------- items

@dataclass
class Item:
    """A mission/fence/rally item as MISSION_ITEM_INT carries it (x, y in degE7)."""
    command: int
    frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    params: tuple = (0.0, 0.0, 0.0, 0.0)
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1
    current: int = 0
    mission_type: int = MISSION

    @property
    def lat(self):
        return self.x * 1e-7

    @property
    def lon(self):
        return self.y * 1e-7


def deg_e7(v):
    return int(round(v * 1e7))


def nan_eq(a, b, tol=1e-4):
    if a is None or b is None:
        return a is b
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def frame_kind(frame):
    """Float and int variants of a frame are the same frame (PX4 answers ITEM_INT in _INT)."""
    return {MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL,
            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(frame, frame)


POSITION_COMMANDS = {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LAND,
                     M.MAV_CMD_NAV_LOITER_UNLIM, 5001, 5002, 5003, 5004, 5100}


def compare_items(sent, got, what, xy_tol=1):
    """Differences (strings) between an uploaded and a downloaded list of items.

    Compares what a vehicle must keep: count, order, commands, frames (float/int variants alike),
    the params that carry meaning for each command, positions (within `xy_tol` degE7; legacy
    MISSION_ITEM carries float32 degrees, ~40 degE7 steps at 47 deg) and altitudes.
    """
    diffs = []
    if len(sent) != len(got):
        return [f"{what}: {len(got)} items downloaded, {len(sent)} uploaded"]
    for i, (s, g) in enumerate(zip(sent, got)):
        tag = f"{what}[{i}]"
        if s.command != g.command:
            diffs.append(f"{tag}: command {g.command}, expected {s.command}")
            continue
        if s.mission_type != g.mission_type:
            diffs.append(f"{tag}: mission_type {g.mission_type}, expected {s.mission_type}")
        if s.command != M.MAV_CMD_DO_CHANGE_SPEED and frame_kind(s.frame) != frame_kind(g.frame):
            diffs.append(f"{tag}: frame {g.frame}, expected {s.frame}")
        if s.autocontinue != g.autocontinue:
            diffs.append(f"{tag}: autocontinue {g.autocontinue}, expected {s.autocontinue}")
        # The params each command defines (MAVLink common.xml).
        used = {M.MAV_CMD_NAV_WAYPOINT: (0, 1), M.MAV_CMD_NAV_LOITER_TIME: (0,),
                M.MAV_CMD_DO_CHANGE_SPEED: (1,), 5001: (0,), 5002: (0,), 5003: (0,),
                5004: (0,)}.get(s.command, ())
        for k in used:
            sv, gv = s.params[k], g.params[k]
            if not nan_eq(float(sv), float(gv)):
                diffs.append(f"{tag} (cmd {s.command}): param{k + 1} {gv}, expected {sv}")
        if s.command in POSITION_COMMANDS and not (s.command == M.MAV_CMD_NAV_LAND
                                                   and s.x == 0 and s.y == 0):
            if abs(s.x - g.x) > xy_tol or abs(s.y - g.y) > xy_tol:
                diffs.append(f"{tag} (cmd {s.command}): x,y {g.x},{g.y}, expected {s.x},{s.y}")
        if s.command in POSITION_COMMANDS | {M.MAV_CMD_NAV_TAKEOFF} and s.command < 5000:
            if s.command != M.MAV_CMD_NAV_LAND and not nan_eq(s.z, g.z, 1e-3):
                diffs.append(f"{tag} (cmd {s.command}): z {g.z}, expected {s.z}")
    return diffs


# ---------------------------------------------------------------- the link

class LinkTimeout(AssertionError):
    pass


class Link:
    """A pymavlink GCS connection that records telemetry while tests wait on it."""

    def __init__(self, url="udpin:0.0.0.0:14550", source_system=255, source_component=0,
                 heartbeat_timeout=15.0, signing_key=None):
        self.m = mavutil.mavlink_connection(url, source_system=source_system,
                                            source_component=source_component)
        # At a speed factor the vehicle's telemetry comes N times faster: a large receive buffer
        # keeps a busy Python loop from losing datagrams (a one-shot MISSION_ITEM_REACHED).
        try:
            self.m.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except (AttributeError, OSError):
            pass
        self.truth = []
        self.reached = []
        self.statustext = []
        self.last = {}
        self.counts = {}
        self.boot_ms = None
        self.heartbeat = None
        self.heartbeat_wall = []
        self.first_frame_magic = None
        # The autopilot's HEARTBEAT (a companion's, forwarded by the vehicle, may come first):
        # the ground station's target is the autopilot, as QGroundControl's is.
        deadline = time.monotonic() + heartbeat_timeout
        hb = None
        while hb is None and time.monotonic() < deadline:
            msg = self.m.wait_heartbeat(timeout=max(0.0, deadline - time.monotonic()))
            if msg is not None and msg.get_srcSystem() == VEHICLE_SYSID \
                    and msg.get_srcComponent() == VEHICLE_COMPID:
                hb = msg
        if hb is None:
            raise LinkTimeout(f"no HEARTBEAT of the vehicle on {url} within {heartbeat_timeout} s")
        self.m.target_system = VEHICLE_SYSID
        self.m.target_component = VEHICLE_COMPID
        if signing_key is not None:
            # MAVLink 2 signing (32-byte key): every frame sent signed, unsigned ones refused.
            # Set once the first frame has switched pymavlink to MAVLink 2 (a new parser,
            # which would not have the key).
            self.m.setup_signing(signing_key, sign_outgoing=True)
        self._handle(hb)

    def close(self):
        try:
            self.m.close()
        except Exception:
            pass

    # -- receiving

    def _handle(self, msg):
        t = msg.get_type()
        if t == "BAD_DATA":
            return
        now = time.monotonic()
        self.counts[t] = self.counts.get(t, 0) + 1
        self.last[t] = msg
        if self.first_frame_magic is None:
            self.first_frame_magic = msg.get_msgbuf()[0]
        if hasattr(msg, "time_boot_ms") and t != "COMMAND_ACK":
            self.boot_ms = msg.time_boot_ms
        if t == "HEARTBEAT" and msg.get_srcSystem() == VEHICLE_SYSID \
                and msg.get_srcComponent() == VEHICLE_COMPID:
            self.heartbeat = msg
            self.heartbeat_wall.append(now)
        elif t == "SIM_STATE":
            lat = msg.lat_int * 1e-7 if msg.lat_int else msg.lat
            lon = msg.lon_int * 1e-7 if msg.lon_int else msg.lon
            self.truth.append(Truth(lat, lon, msg.alt, msg.vn, msg.ve, msg.vd, self.boot_ms, now))
        elif t == "MISSION_ITEM_REACHED":
            self.reached.append(Reached(msg.seq, len(self.truth), now))
        elif t == "STATUSTEXT":
            self.statustext.append(msg.text)

    def recv(self, types=None, cond=None, timeout=5.0, what=None):
        """The next message of one of `types` satisfying `cond`; LinkTimeout after `timeout`."""
        if isinstance(types, str):
            types = {types}
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"timed out after {timeout:.1f} s waiting for "
                                  f"{what or types}")
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.25))
            if msg is None:
                continue
            self._handle(msg)
            if types is not None and msg.get_type() not in types:
                continue
            if cond is None or cond(msg):
                return msg

    def wait(self, pred, timeout, what):
        """Keeps receiving until pred() is true; LinkTimeout after `timeout` (wall s)."""
        deadline = time.monotonic() + timeout
        while not pred():
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"timed out after {timeout:.1f} s waiting for {what}")
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.25))
            if msg is not None:
                self._handle(msg)

    def pump(self, seconds):
        """Receives (and records) everything for `seconds`."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            msg = self.m.recv_match(blocking=True, timeout=min(0.25, deadline - time.monotonic()))
            if msg is not None:
                self._handle(msg)

    # -- state

    @property
    def ts(self):
        return self.m.target_system

    @property
    def tc(self):
        return self.m.target_component

    def armed(self):
        return bool(self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode(self):
        return mode_name(self.heartbeat.custom_mode)

    def wait_mode(self, name, timeout=10.0):
        self.wait(lambda: self.mode() == name, timeout,
                  f"HEARTBEAT custom_mode {PX4_MODE[name]} ({name}); last {self.mode()}")

    def wait_armed(self, armed=True, timeout=10.0):
        self.wait(lambda: self.armed() == armed, timeout,
                  f"HEARTBEAT base_mode {'with' if armed else 'without'} SAFETY_ARMED (128)")

    # -- commands

    def wait_armable(self, timeout=15.0):
        """Waits for the vehicle's pre-arm checks to pass (SYS_STATUS health bit
        MAV_SYS_STATUS_PREARM_CHECK), as a ground station waits before it offers to arm: a
        vehicle just started refuses ARM (TEMPORARILY_REJECTED, estimator not ready). Returns
        whether they passed; the caller's ARM then tells what the vehicle says."""
        try:
            self.recv("SYS_STATUS",
                      lambda s: s.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK,
                      timeout, "SYS_STATUS with the pre-arm checks passed")
            return True
        except LinkTimeout:
            return False

    def command(self, cmd, params=(0, 0, 0, 0, 0, 0, 0), timeout=1.0, attempts=3):
        """COMMAND_LONG with retries (confirmation counts up); returns the final COMMAND_ACK.
        An ARM (param1 1) waits for the pre-arm checks first (wait_armable)."""
        p = list(params) + [0.0] * (7 - len(params))
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM and p[0] == 1 and p[1] == 0:
            self.wait_armable()
        for attempt in range(attempts):
            self.m.mav.command_long_send(self.ts, self.tc, cmd, attempt, *p)
            try:
                return self._ack(cmd, timeout)
            except LinkTimeout:
                continue
        raise LinkTimeout(f"no COMMAND_ACK for command {cmd} after {attempts} attempts")

    def command_int(self, cmd, frame, params=(0, 0, 0, 0), x=0, y=0, z=0.0, timeout=1.0,
                    attempts=3):
        for _ in range(attempts):
            self.m.mav.command_int_send(self.ts, self.tc, frame, cmd, 0, 0, *params, x, y, z)
            try:
                return self._ack(cmd, timeout)
            except LinkTimeout:
                continue
        raise LinkTimeout(f"no COMMAND_ACK for COMMAND_INT {cmd} after {attempts} attempts")

    def _ack(self, cmd, timeout):
        ack = self.recv("COMMAND_ACK", lambda a: a.command == cmd, timeout,
                        f"COMMAND_ACK for command {cmd}")
        src = (ack.get_srcSystem(), ack.get_srcComponent())
        assert src == (VEHICLE_SYSID, VEHICLE_COMPID), f"COMMAND_ACK {cmd} came from {src}"
        while ack.result == M.MAV_RESULT_IN_PROGRESS:
            ack = self.recv("COMMAND_ACK", lambda a: a.command == cmd, 10.0,
                            f"final COMMAND_ACK for command {cmd} after IN_PROGRESS")
        return ack

    def command_ok(self, cmd, params=(0, 0, 0, 0, 0, 0, 0), what=None):
        ack = self.command(cmd, params)
        assert ack.result == M.MAV_RESULT_ACCEPTED, (
            f"{what or cmd}: COMMAND_ACK result {ack.result} ({MAV_RESULT.get(ack.result)}), "
            f"expected 0 (ACCEPTED); last STATUSTEXT {self.statustext[-3:]}, "
            f"time_boot_ms {self.boot_ms}")
        return ack

    def set_message_interval(self, msg_id, hz):
        return self.command_ok(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                               (msg_id, 1e6 / hz if hz > 0 else -1),
                               f"SET_MESSAGE_INTERVAL({msg_id}, {hz} Hz)")

    def request_message(self, msg_id, type_name, timeout=3.0):
        self.command_ok(M.MAV_CMD_REQUEST_MESSAGE, (msg_id,), f"REQUEST_MESSAGE({msg_id})")
        return self.recv(type_name, timeout=timeout, what=f"{type_name} after REQUEST_MESSAGE")

    # -- parameters

    def param_get(self, name, timeout=1.0, attempts=3):
        """PARAM_REQUEST_READ -> (value decoded by its type, param_type)."""
        for _ in range(attempts):
            self.m.mav.param_request_read_send(self.ts, self.tc, name.encode(), -1)
            try:
                pv = self.recv("PARAM_VALUE", lambda p: p.param_id == name, timeout,
                               f"PARAM_VALUE {name}")
                return decode_param(pv), pv.param_type
            except LinkTimeout:
                continue
        raise LinkTimeout(f"no PARAM_VALUE for {name} after {attempts} PARAM_REQUEST_READs")

    def param_set(self, name, value, ptype, timeout=1.0, attempts=3):
        """PARAM_SET (INT32 bytewise, like PX4/MAVSDK) -> the echoed (value, type)."""
        for _ in range(attempts):
            self.m.param_set_send(name, encode_param(value, ptype), ptype)
            try:
                pv = self.recv("PARAM_VALUE", lambda p: p.param_id == name, timeout,
                               f"PARAM_VALUE echo of {name}")
                return decode_param(pv), pv.param_type
            except LinkTimeout:
                continue
        raise LinkTimeout(f"no PARAM_VALUE echo for PARAM_SET {name} after {attempts} tries")

    # -- missions

    def upload(self, items, mission_type=MISSION, use_int=True, step_timeout=1.0, retries=5):
        """Mission protocol upload; returns the MISSION_ACK (its .type is the result).

        Answers MISSION_REQUEST_INT and MISSION_REQUEST alike, with MISSION_ITEM_INT or, if
        use_int is False, the legacy MISSION_ITEM (float degrees)."""
        self.requests = []
        self.m.mav.mission_count_send(self.ts, self.tc, len(items), mission_type)
        last_sent = lambda: self.m.mav.mission_count_send(self.ts, self.tc, len(items),
                                                          mission_type)
        tries = 0
        while True:
            try:
                # Only the vehicle's answers to us, as a ground station takes them: another
                # component's mission traffic (a companion's download) is not ours.
                msg = self.recv({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"},
                                lambda r: r.mission_type == mission_type
                                and r.get_srcSystem() == VEHICLE_SYSID
                                and r.get_srcComponent() == VEHICLE_COMPID
                                and r.target_system in (0, self.m.source_system),
                                step_timeout, "MISSION_REQUEST(_INT)/MISSION_ACK during upload")
            except LinkTimeout:
                tries += 1
                if tries > retries:
                    raise LinkTimeout(f"upload of {len(items)} items (type {mission_type}) "
                                      f"stalled; requests so far {self.requests}")
                last_sent()
                continue
            tries = 0
            if msg.get_type() == "MISSION_ACK":
                return msg
            self.requests.append((msg.get_type(), msg.seq))
            assert 0 <= msg.seq < len(items), f"vehicle requested seq {msg.seq} of {len(items)}"
            it = items[msg.seq]
            send = self._item_sender(msg.seq, it, mission_type, use_int)
            send()
            last_sent = send

    def _item_sender(self, seq, it, mission_type, use_int):
        current = it.current
        if use_int:
            return lambda: self.m.mav.mission_item_int_send(
                self.ts, self.tc, seq, it.frame, it.command, current, it.autocontinue,
                *it.params, it.x, it.y, it.z, mission_type)
        frame = frame_kind(it.frame)
        return lambda: self.m.mav.mission_item_send(
            self.ts, self.tc, seq, frame, it.command, current, it.autocontinue,
            *it.params, it.x * 1e-7, it.y * 1e-7, it.z, mission_type)

    def upload_ok(self, items, mission_type=MISSION, use_int=True):
        ack = self.upload(items, mission_type, use_int)
        assert ack.type == M.MAV_MISSION_ACCEPTED, (
            f"upload of {len(items)} items of type {mission_type}: MISSION_ACK type {ack.type} "
            f"({MAV_MISSION_RESULT.get(ack.type)}), expected 0 (ACCEPTED)")
        seqs = sorted({s for _, s in self.requests})
        assert seqs == list(range(len(items))), f"vehicle requested {self.requests}"
        return ack

    def download(self, mission_type=MISSION, use_int=True, step_timeout=1.0, retries=5):
        """Mission protocol download -> list of Item."""
        def ask_list():
            self.m.mav.mission_request_list_send(self.ts, self.tc, mission_type)
        count = None
        for _ in range(retries):
            ask_list()
            try:
                count = self.recv("MISSION_COUNT", lambda c: c.mission_type == mission_type,
                                  step_timeout, f"MISSION_COUNT of type {mission_type}").count
                break
            except LinkTimeout:
                continue
        if count is None:
            raise LinkTimeout(f"no MISSION_COUNT (type {mission_type}) for MISSION_REQUEST_LIST")
        items = []
        want = "MISSION_ITEM_INT" if use_int else "MISSION_ITEM"
        for seq in range(count):
            for attempt in range(retries):
                if use_int:
                    self.m.mav.mission_request_int_send(self.ts, self.tc, seq, mission_type)
                else:
                    self.m.mav.mission_request_send(self.ts, self.tc, seq, mission_type)
                try:
                    it = self.recv(want, lambda i: i.seq == seq and i.mission_type == mission_type,
                                   step_timeout, f"{want} seq {seq} type {mission_type}")
                    break
                except LinkTimeout:
                    if attempt == retries - 1:
                        raise
            if use_int:
                x, y = it.x, it.y
            else:
                x = deg_e7(it.x) if math.isfinite(it.x) else 0
                y = deg_e7(it.y) if math.isfinite(it.y) else 0
            items.append(Item(it.command, it.frame, (it.param1, it.param2, it.param3, it.param4),
                              x, y, it.z, it.autocontinue, it.current, it.mission_type))
        self.m.mav.mission_ack_send(self.ts, self.tc, M.MAV_MISSION_ACCEPTED, mission_type)
        return items

    def clear(self, mission_type=MISSION):
        self.m.mav.mission_clear_all_send(self.ts, self.tc, mission_type)
        ack = self.recv("MISSION_ACK", lambda a: a.mission_type == mission_type, 2.0,
                        f"MISSION_ACK for MISSION_CLEAR_ALL type {mission_type}")
        assert ack.type == M.MAV_MISSION_ACCEPTED, f"CLEAR_ALL type {mission_type}: {ack.type}"

    # -- waiting for the flight

    def home(self):
        hp = self.last.get("HOME_POSITION") or self.request_message(
            M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION")
        return Home(hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)

    def wait_reached(self, seq, timeout):
        self.wait(lambda: any(r.seq == seq for r in self.reached), timeout,
                  f"MISSION_ITEM_REACHED seq {seq} (got {[r.seq for r in self.reached]}, "
                  f"mode {self.mode()})")

    def wait_landed_disarmed(self, timeout, disarm_after=10.0):
        """Waits for EXTENDED_SYS_STATE ON_GROUND, then for the disarm (sending DISARM if the
        vehicle has not disarmed by itself `disarm_after` s later). Returns True if it disarmed
        by itself."""
        def landed():
            es = self.last.get("EXTENDED_SYS_STATE")
            return (es is not None and es.landed_state == M.MAV_LANDED_STATE_ON_GROUND) \
                or not self.armed()
        self.wait(landed, timeout, "EXTENDED_SYS_STATE landed_state 1 (ON_GROUND) or disarm")
        try:
            self.wait(lambda: not self.armed(), disarm_after, "auto-disarm")
            return True
        except LinkTimeout:
            self.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, (0,), "DISARM after landing")
            self.wait_armed(False, 5.0)
            return False


def encode_param(value, ptype):
    """The float field of PARAM_SET/PARAM_VALUE: integer types travel bytewise (PX4)."""
    if ptype in (M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT16,
                 M.MAV_PARAM_TYPE_UINT16, M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8):
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param(pv):
    if pv.param_type in (M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT16,
                         M.MAV_PARAM_TYPE_UINT16, M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8):
        return struct.unpack("<i", struct.pack("<f", pv.param_value))[0]
    return pv.param_value


# ---------------------------------------------------------------- truth checks

def fence_exclusions(home, fence):
    """The exclusion circles ((n, e), r) and polygons [(n, e), ...] of fence items, NE metres."""
    circles = [(home.to_ne(f.lat, f.lon), f.params[0]) for f in fence if f.command == 5004]
    polys, cur = [], []
    for f in fence:
        if f.command == 5002:
            cur.append(home.to_ne(f.lat, f.lon))
            if len(cur) == int(f.params[0]):
                polys.append(cur)
                cur = []
    return circles, polys


def fence_clearance(circles, polys, p):
    """Distance (m) from p to the nearest exclusion (negative inside a circle)."""
    best = math.inf
    for (cn, ce), r in circles:
        best = min(best, math.hypot(p[0] - cn, p[1] - ce) - r)
    for poly in polys:
        best = min(best, polygon_clearance(p, poly))
    return best


def truth_ne(home, t):
    return home.to_ne(t.lat, t.lon)


def closest_approach(home, truth, lat, lon, lo=0, hi=None):
    """Smallest horizontal distance (m) of the truth path (samples lo..hi, joined by straight
    segments) to (lat, lon); returns (distance, index of the nearer sample)."""
    pts = [truth_ne(home, t) for t in truth[lo:hi]]
    target = home.to_ne(lat, lon)
    if not pts:
        return math.inf, None
    if len(pts) == 1:
        return math.hypot(pts[0][0] - target[0], pts[0][1] - target[1]), lo
    best, best_i = math.inf, None
    for i in range(len(pts) - 1):
        d, t = seg_point_dist(pts[i], pts[i + 1], target)
        if d < best:
            best, best_i = d, lo + i + (1 if t > 0.5 else 0)
    return best, best_i


def check_waypoints_passed(home, truth, reached, waypoints, acc_default, slack_samples=40):
    """For each (seq, Item) waypoint: the truth came within its acceptance radius + GPS margin,
    horizontally, between the previous item's MISSION_ITEM_REACHED and shortly after its own,
    at an altitude within NAV_MC_ALT_RAD-like 0.8 m + margin of the item's. Returns problems."""
    problems = []
    first = {}
    for r in reached:
        first.setdefault(r.seq, r)
    for seq, it in waypoints:
        if seq not in first:
            problems.append(f"item {seq}: no MISSION_ITEM_REACHED")
            continue
        prev = [first[s].truth_index for s in first if s < seq]
        lo = max(prev) if prev else 0
        hi = first[seq].truth_index + slack_samples
        acc = it.params[1] if it.params[1] > 0 else acc_default
        d, i = closest_approach(home, truth, it.lat, it.lon, lo, hi)
        print(f"item {seq}: truth passed {d:.2f} m from the waypoint (acceptance {acc:.1f} m)")
        if not d <= acc + GPS_MARGIN_H_M:
            problems.append(f"item {seq}: truth passed {d:.2f} m from the waypoint, more than "
                            f"acceptance {acc:.1f} m + margin {GPS_MARGIN_H_M} m")
            continue
        alt_rel = truth[i].alt - home.alt
        want = it.z if it.frame in (MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else it.z - home.alt
        if abs(alt_rel - want) > 0.8 + GPS_MARGIN_V_M:
            problems.append(f"item {seq}: truth altitude {alt_rel:.1f} m above home at the "
                            f"closest approach, item altitude {want:.1f} m")
    return problems
