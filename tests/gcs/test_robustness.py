"""Protocol robustness from a ground station's side.

Garbage datagrams, bad CRCs, truncated and oversized frames and a flood sent to the vehicle's GCS
port do not kill it or stop its heartbeats; a valid frame still gets through afterwards (and
after garbage in the same datagram); MAVLink 1 frames are understood. A mission upload abandoned
midway times out (the vehicle stops re-requesting) and leaves the old mission; invalid items are
refused with the matching MAV_MISSION_RESULT and leave it too.
"""

import math
import os
import random
import socket
import time

import pytest
from pymavlink.dialects.v10 import common as mav1
from pymavlink.dialects.v20 import common as mav2

from conftest import VEHICLE_GCS_PORT
from mavhelpers import (MAV_MISSION_RESULT, MISSION, M, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, Item, Link, LinkTimeout,
                        compare_items, deg_e7)

VEHICLE = ("127.0.0.1", VEHICLE_GCS_PORT)


class RawPeer:
    """A bare UDP socket talking to the vehicle's GCS port, with its own MAVLink parser."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.enc2 = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.enc1 = mav1.MAVLink(None, srcSystem=255, srcComponent=190)
        self.dec = mav2.MAVLink(None)
        self.dec.robust_parsing = True

    def send(self, data):
        self.sock.sendto(data, VEHICLE)

    def frame(self, msg, v1=False):
        return msg.pack(self.enc1 if v1 else self.enc2)

    def recv(self, pred, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                break
            for m in self.dec.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA" and pred(m):
                    return m
        raise LinkTimeout(f"raw peer: no {what} within {timeout} s")

    def close(self):
        self.sock.close()


def heartbeat_frame(peer):
    return peer.frame(mav2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))


def garbage_datagrams(peer):
    rnd = random.Random(7)
    hb = heartbeat_frame(peer)
    prr = peer.frame(mav2.MAVLink_param_request_read_message(1, 1, b"MPC_XY_CRUISE", -1))
    out = []
    out += [bytes(rnd.getrandbits(8) for _ in range(rnd.randint(1, 300))) for _ in range(200)]
    bad_crc = bytearray(prr)
    bad_crc[-1] ^= 0xFF
    bad_crc[-2] ^= 0x55
    out.append(bytes(bad_crc))
    bad_v1 = bytearray(peer.frame(mav1.MAVLink_param_request_read_message(1, 1, b"X", -1), True))
    bad_v1[-1] ^= 0xFF
    out.append(bytes(bad_v1))
    out += [hb[:n] for n in range(1, len(hb))]          # every truncation of a heartbeat
    out += [prr[:n] for n in (1, 5, 9, 10, 20, len(prr) - 1)]
    oversized = bytearray(prr)
    oversized[1] = 255                                  # payload length beyond the datagram
    out.append(bytes(oversized))
    out.append(b"")                                     # empty datagram
    out.append(b"\xfd" * 65000)                         # huge datagram of magic bytes
    out.append(b"\xfe" * 4000)
    out.append(b"\xfd\x09\x01\x00\x00\xff\x00\xff\xff\xff" + b"\x00" * 20)  # unknown msg id
    # Bad signature flag (incompat_flags = 1) without a valid signature.
    signed = bytearray(hb)
    signed[2] = 0x01
    out.append(bytes(signed))
    return out


def test_garbage_does_not_kill_the_vehicle(vehicle):
    link = Link("udpin:0.0.0.0:14550")
    peer = RawPeer()
    try:
        for d in garbage_datagrams(peer):
            peer.send(d)
        # A flood: 20000 random datagrams as fast as we can send them.
        rnd = os.urandom(64 * 1024)
        for i in range(20000):
            off = (i * 37) % (len(rnd) - 300)
            peer.send(rnd[off:off + 20 + i % 250])
        # Still alive and still talking: heartbeats (1 Hz sim time) keep coming...
        n0 = len(link.heartbeat_wall)
        window = max(3.0, 4.0 / vehicle.speed)
        link.pump(window)
        got = len(link.heartbeat_wall) - n0
        want = max(2, int(0.5 * window * vehicle.speed))
        assert got >= want, f"{got} heartbeats in {window:.1f} s after the garbage, expected {want}+"
        assert vehicle.alive(), "the vehicle process died"
        # ... and it still answers, on the GCS link and to the raw peer.
        value, ptype = link.param_get("MPC_XY_CRUISE")
        assert ptype == M.MAV_PARAM_TYPE_REAL32 and value > 0
        peer.send(peer.frame(mav2.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1)))
        peer.recv(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT",
                  3.0, "PARAM_VALUE MIS_TAKEOFF_ALT after garbage")
    finally:
        peer.close()
        link.close()


def test_valid_frame_after_garbage_in_one_datagram(vehicle):
    """A MAVLink parser skips to the next magic byte, and past a frame whose CRC fails (as the C
    library's byte-wise parser does); a valid frame after either in one datagram gets through."""
    peer = RawPeer()
    try:
        peer.send(heartbeat_frame(peer))
        for name, prefix in (("garbage", b"\x00\x13garbage\x01\x02"),
                             ("a bad-CRC frame", bad_crc_frame(peer))):
            pid = b"RTL_RETURN_ALT" if name == "garbage" else b"MPC_XY_CRUISE"
            good = peer.frame(mav2.MAVLink_param_request_read_message(1, 1, pid, -1))
            peer.send(prefix + good)
            peer.recv(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == pid.decode(),
                      3.0, f"PARAM_VALUE {pid.decode()} for a request behind {name} in one datagram")
    finally:
        peer.close()


def bad_crc_frame(peer):
    f = bytearray(peer.frame(mav2.MAVLink_param_request_read_message(1, 1, b"NAV_ACC_RAD", -1)))
    f[-1] ^= 0xFF
    return bytes(f)


def test_mavlink1_frames_are_understood(vehicle):
    peer = RawPeer()
    try:
        peer.send(peer.frame(mav1.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), v1=True))
        peer.send(peer.frame(mav1.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
            0, 0, 0, 0, 0, 0), v1=True))
        ack = peer.recv(lambda m: m.get_type() == "COMMAND_ACK"
                        and m.command == M.MAV_CMD_REQUEST_MESSAGE, 3.0,
                        "COMMAND_ACK for a MAVLink 1 COMMAND_LONG")
        assert ack.result == M.MAV_RESULT_ACCEPTED, ack
        av = peer.recv(lambda m: m.get_type() == "AUTOPILOT_VERSION", 3.0, "AUTOPILOT_VERSION")
        assert av.get_srcComponent() == 1
        for bit in (4, 8, 8192, 16384, 32768):  # MISSION_INT, COMMAND_INT, MAVLINK2, ...
            assert av.capabilities & bit, f"AUTOPILOT_VERSION capabilities {av.capabilities:#x} lack {bit}"
        prr = peer.frame(mav1.MAVLink_param_request_read_message(1, 1, b"MPC_XY_CRUISE", -1), True)
        peer.send(prr)
        peer.recv(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_XY_CRUISE",
                  3.0, "PARAM_VALUE for a MAVLink 1 PARAM_REQUEST_READ")
    finally:
        peer.close()


def small_mission(home, n):
    items = []
    for i in range(n):
        lat, lon = home.to_latlon(-10.0 * (i + 1), -5.0 * i)
        items.append(Item(M.MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                          (0.0, 2.0, 0.0, math.nan), deg_e7(lat), deg_e7(lon), 15.0 + i))
    return items


def test_abandoned_upload_times_out_and_keeps_the_old_mission(vehicle):
    link = Link("udpin:0.0.0.0:14550")
    try:
        home = link.home()
        old = link.download(MISSION)
        assert len(old) == 5, f"the scenario's mission has 5 items, downloaded {len(old)}"
        new = small_mission(home, 6)
        link.m.mav.mission_count_send(link.ts, link.tc, len(new), MISSION)
        answered = 0
        while answered < 2:
            r = link.recv({"MISSION_REQUEST_INT", "MISSION_REQUEST"}, None, 2.0, "MISSION_REQUEST")
            it = new[r.seq]
            link.m.mav.mission_item_int_send(link.ts, link.tc, r.seq, it.frame, it.command, 0, 1,
                                             *it.params, it.x, it.y, it.z, MISSION)
            answered = max(answered, r.seq + 1)
        # Now we vanish. The vehicle re-requests item 2 for a while, then gives up.
        t0 = time.monotonic()
        retries = []
        quiet_for = 3.0
        while True:
            try:
                r = link.recv({"MISSION_REQUEST_INT", "MISSION_REQUEST"}, None, quiet_for,
                              "re-request")
                retries.append((round(time.monotonic() - t0, 2), r.seq))
                assert time.monotonic() - t0 < 20.0, f"vehicle keeps re-requesting: {retries[-5:]}"
            except LinkTimeout:
                break
        assert retries and all(s == 2 for _, s in retries), \
            f"re-requests after the client vanished: {retries} (expected some for seq 2)"
        got = link.download(MISSION)
        diffs = compare_items(old, got, "mission after abandoned upload")
        assert not diffs, "\n".join(diffs)
        # The protocol state machine is free again: a full upload works.
        link.upload_ok(new[:3], MISSION)
        diffs = compare_items(new[:3], link.download(MISSION), "mission after a new upload")
        assert not diffs, "\n".join(diffs)
    finally:
        link.close()


BAD_ITEMS = [
    # (what, field changes, the matching MAV_MISSION_RESULT)
    ("latitude 95 deg", dict(x=950000000), M.MAV_MISSION_INVALID_PARAM5_X),
    ("longitude 190 deg", dict(y=1900000000), M.MAV_MISSION_INVALID_PARAM6_Y),
    ("altitude NaN", dict(z=math.nan), M.MAV_MISSION_INVALID_PARAM7),
    ("unsupported command 31000", dict(command=31000), M.MAV_MISSION_UNSUPPORTED),
    ("unsupported frame 4 (LOCAL_ENU)", dict(frame=4), M.MAV_MISSION_UNSUPPORTED_FRAME),
]


@pytest.mark.parametrize("legacy", [False, True], ids=["MISSION_ITEM_INT", "MISSION_ITEM"])
def test_invalid_items_are_refused_and_keep_the_old_mission(vehicle, legacy):
    link = Link("udpin:0.0.0.0:14550")
    try:
        home = link.home()
        old = link.download(MISSION)
        assert len(old) == 5
        results = []
        for what, change, want in BAD_ITEMS:
            items = small_mission(home, 3)
            for k, v in change.items():
                setattr(items[1], k, v)
            ack = link.upload(items, MISSION, use_int=not legacy)
            results.append((what, ack.type))
            got = link.download(MISSION)
            diffs = compare_items(old, got, f"mission after refused item ({what})")
            assert not diffs, "\n".join(diffs)
        bad = [(w, f"{t} ({MAV_MISSION_RESULT.get(t)})", f"{want} ({MAV_MISSION_RESULT[want]})")
               for (w, t), (_, _, want) in zip(results, BAD_ITEMS) if t != want]
        assert not bad, "MISSION_ACK results (item, got, expected): " + repr(bad)
        # Legacy MISSION_ITEM upload and MISSION_REQUEST download of a valid mission.
        items = small_mission(home, 3)
        link.upload_ok(items, MISSION, use_int=not legacy)
        got = link.download(MISSION, use_int=not legacy)
        diffs = compare_items(items, got, "mission (legacy)" if legacy else "mission",
                              xy_tol=40 if legacy else 1)
        assert not diffs, "\n".join(diffs)
    finally:
        link.close()
