"""MAVLink 2 signing against `rcaapf sim --signing-key`, with the ground stations' own signing.

- pymavlink with `setup_signing` flies a mission (take-off, a waypoint, a landing) on the GCS
  link while another pymavlink socket, unsigned, commands a force-disarm and RTL in the air:
  the vehicle ignores it and lands where the mission says.
- MAVProxy's `arm throttle` is ignored before `signing setup PASSPHRASE` and obeyed after it;
  on a udpin link of the vehicle, MAVProxy is answered only once it signs (`signing key`).

Both sign on their wall clock: the vehicle's signing clock starts at the present
(`--signing-epoch`), as the README says to run it for such ground stations.
"""

import hashlib
import math
import socket
import subprocess
import sys
import threading
import time

import pytest

from mavhelpers import (M, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MISSION, Item, Link, deg_e7,
                        truth_ne)
from pymavlink import mavutil
from conftest import die_with_parent
from test_mavproxy import MAVPROXY, MavProxy

PASSPHRASE = "rcaapf-gcs-signing-test"
KEY = hashlib.sha256(PASSPHRASE.encode("ascii")).digest()
TAKEOFF_ALT = 15.0
WAYPOINT_NE = (-40.0, 0.0)
LAND_NE = (-40.0, -30.0)


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def signed_vehicle(sim, tmp_path, speed):
    key_file = tmp_path / "link.key"
    key_file.write_text(PASSPHRASE + "\n")
    return sim(speed=speed, args=["--signing-key", key_file,
                                  "--signing-epoch", int(time.time())])


@pytest.mark.timeout_s(240)
def test_pymavlink_signed_mission_ignores_an_unsigned_sender(sim, tmp_path):
    vehicle = signed_vehicle(sim, tmp_path, 5)
    link = Link("udpin:0.0.0.0:14550", signing_key=KEY)
    # The vehicle's GCS link (udpout from 127.0.0.1:18570) takes datagrams from anyone.
    intruder = mavutil.mavlink_connection("udpout:127.0.0.1:18570", source_system=254)
    try:
        signing = link.m.mav.signing
        link.pump(1.0)
        assert signing.goodsig_count > 0 and signing.badsig_count == 0, \
            f"vehicle frames verified: {signing.goodsig_count}, failed {signing.badsig_count}"
        link.set_message_interval(M.MAVLINK_MSG_ID_SIM_STATE, 20)
        home = link.home()
        items = [Item(M.MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      (0.0, 0.0, 0.0, math.nan), deg_e7(home.lat), deg_e7(home.lon),
                      TAKEOFF_ALT, current=1)]
        for cmd, (n, e), alt in ((M.MAV_CMD_NAV_WAYPOINT, WAYPOINT_NE, TAKEOFF_ALT),
                                 (M.MAV_CMD_NAV_LAND, LAND_NE, 0.0)):
            lat, lon = home.to_latlon(n, e)
            items.append(Item(cmd, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                              (0.0, 2.0, 0.0, math.nan), deg_e7(lat), deg_e7(lon), alt))
        link.upload_ok(items, MISSION)
        link.m.arducopter_arm()
        ack = link._ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 2.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED, f"signed ARM: result {ack.result}"
        link.wait_armed(True, 5.0)
        link.m.set_mode_auto()
        link.wait_mode("AUTO.MISSION", 5.0)
        # In the air: the unsigned intruder's force-disarm and RTL, a few times each.
        link.wait(lambda: link.truth and link.truth[-1].alt - home.alt > 5.0, 30,
                  "climbing above 5 m")
        for _ in range(5):
            intruder.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                           0, 21196, 0, 0, 0, 0, 0)
            intruder.mav.command_long_send(1, 1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0,
                                           0, 0, 0, 0, 0, 0, 0)
            link.pump(0.2)
            assert link.armed(), "the unsigned force-disarm was obeyed"
            assert link.mode() == "AUTO.MISSION", f"mode {link.mode()} after the unsigned RTL"
        link.wait_landed_disarmed(200.0 / vehicle.speed + 30)
        link.pump(0.5)
        assert signing.badsig_count == 0, f"{signing.badsig_count} vehicle frames failed"
    finally:
        intruder.close()
        link.close()
    n, e = truth_ne(home, link.truth[-1])
    d = math.hypot(n - LAND_NE[0], e - LAND_NE[1])
    assert d < 3.0, f"landed {d:.1f} m from the mission's landing point"


@pytest.mark.timeout_s(120)
def test_mavproxy_signing_setup_connects(sim, tmp_path):
    if not MAVPROXY.exists():
        pytest.fail(f"{MAVPROXY} not installed (tests/gcs/requirements.txt pins MAVProxy)")
    signed_vehicle(sim, tmp_path, 2)
    mp = MavProxy(tmp_path, tmp_path / "mavproxy.log")
    try:
        mp.expect("Detected vehicle 1:1", 30)
        # Unsigned, its commands are dropped.
        mp.send("arm throttle")
        time.sleep(3.0)
        assert not any(l.endswith("ARMED") and "DISARMED" not in l for l in mp.lines), \
            "an unsigned arm was obeyed"
        mp.send(f"signing setup {PASSPHRASE}")
        mp.expect("Sent secret_key", 10)
        before = len(mp.lines)
        mp.send("arm throttle")
        mp.expect(r"(^|> )ARMED$", 15, since=before)
        mp.send("disarm")
        mp.expect(r"(^|> )DISARMED$", 15)
    finally:
        mp.close()


class MavProxyTo(MavProxy):
    """MAVProxy with another master (`--master=URL`)."""

    def __init__(self, master, workdir, log_path):
        self.cmd = [sys.executable, str(MAVPROXY), f"--master={master}",
                    f"--state-basedir={workdir}", f"--logfile={workdir / 'mav.tlog'}"]
        self.lines = []
        self.cursor = 0
        self._log = open(log_path, "w", encoding="utf-8", errors="replace")
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, cwd=workdir,
                                     preexec_fn=die_with_parent)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()


@pytest.mark.timeout_s(120)
def test_mavproxy_reaches_an_exposed_signed_udpin_link(sim, tmp_path):
    """The README's way to expose a link: the vehicle binds a udpin GCS link with signing, and
    MAVProxy sends to it with `signing key PASSPHRASE`: it is heard (it becomes a peer only
    with signed frames) and its arm is obeyed."""
    if not MAVPROXY.exists():
        pytest.fail(f"{MAVPROXY} not installed (tests/gcs/requirements.txt pins MAVProxy)")
    key_file = tmp_path / "link.key"
    key_file.write_text(PASSPHRASE + "\n")
    port = free_udp_port()
    sim(speed=2, args=["--gcs", f"udpin:127.0.0.1:{port}", "--signing-key", key_file,
                       "--signing-epoch", int(time.time())])
    mp = MavProxyTo(f"udpout:127.0.0.1:{port}", tmp_path, tmp_path / "mavproxy.log")
    try:
        time.sleep(2.0)
        assert not any("Detected vehicle" in l for l in mp.lines), \
            "an unsigned MAVProxy was answered"
        mp.send(f"signing key {PASSPHRASE}")
        mp.expect("Detected vehicle 1:1", 30)
        mp.send("arm throttle")
        mp.expect(r"(^|> )ARMED$", 15)
        mp.send("disarm")
        mp.expect(r"(^|> )DISARMED$", 15)
    finally:
        mp.close()
