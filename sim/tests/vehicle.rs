//! The MAVLink vehicle endpoint over an in-memory link: command acks, parameter round trips,
//! the mission protocol with lost and duplicated packets, invalid items, abandoned uploads,
//! garbage, and a mission flown over MAVLink.
mod common;

use common::{e, wp_item};
use mavlink::dialects::common::{self as c, MavMessage as M};
use num_traits::FromPrimitive;
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::vehicle::endpoint::VehicleEndpoint;

/// A scripted ground station on link 0.
struct Gcs {
    sim: Simulation,
    ep: VehicleEndpoint,
    seq: u8,
    inbox: Vec<AnyMessage>,
}

impl Gcs {
    fn new(mission: Vec<rcaapf_sim::mission::MissionItem>) -> Self {
        let sim = Simulation::new(common::config(mission)).unwrap();
        let ep = VehicleEndpoint::new(2, &sim);
        let mut g = Self {
            sim,
            ep,
            seq: 0,
            inbox: Vec::new(),
        };
        g.run(2.0);
        g
    }

    fn send(&mut self, m: M) {
        let bytes = codec::encode_v2(&m.into(), 245, 190, self.seq);
        self.seq = self.seq.wrapping_add(1);
        self.ep.handle_datagram(&mut self.sim, 0, &bytes);
        self.drain();
    }

    fn send_raw(&mut self, bytes: &[u8]) {
        self.ep.handle_datagram(&mut self.sim, 0, bytes);
        self.drain();
    }

    fn drain(&mut self) {
        while let Some(out) = self.ep.poll_transmit() {
            if !out.goes_to(0) {
                // Our own frames forwarded to the other link (MAVLink routing), or the other
                // link's own telemetry streams: not for us.
                assert!(
                    out.link == Some(1) || (out.goes_to(1) && out.skip == Some(0)),
                    "{out:?}"
                );
                continue;
            }
            assert!(
                out.link.is_none() || out.link == Some(0),
                "reply on the link it came from"
            );
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&out.bytes, &mut frames, &mut errors);
            assert!(errors.is_empty(), "vehicle sent a bad frame: {errors:?}");
            for f in frames {
                assert_eq!(
                    (f.header.system_id, f.header.component_id, f.header.version),
                    (1, 1, 2)
                );
                self.inbox
                    .push(f.message.expect("vehicle sends known messages"));
            }
        }
    }

    /// Advances simulated time.
    fn run(&mut self, secs: f64) {
        let t_end = self.sim.time().as_secs_f64() + secs;
        while self.sim.time().as_secs_f64() < t_end {
            assert!(self.sim.step().is_none(), "{:?}", self.sim.outcome());
            self.ep.poll(&mut self.sim);
            self.drain();
        }
    }

    fn take<T>(&mut self, pick: impl Fn(&M) -> Option<T>) -> Vec<T> {
        let mut out = Vec::new();
        self.inbox.retain(|m| match m {
            AnyMessage::Common(cm) => match pick(cm) {
                Some(v) => {
                    out.push(v);
                    false
                }
                None => true,
            },
            _ => true,
        });
        out
    }

    fn acks(&mut self) -> Vec<(u32, u32)> {
        self.take(|m| match m {
            M::COMMAND_ACK(a) => Some((a.command as u32, a.result as u32)),
            _ => None,
        })
    }

    fn command(&mut self, cmd: u32, p: [f32; 7]) -> u32 {
        self.inbox.clear();
        if c::MavCmd::from_u32(cmd).is_none() {
            // An id the dialect cannot hold: patch it into the payload (command at offset 28).
            let mut payload = vec![0u8; 33];
            payload[28..30].copy_from_slice(&(cmd as u16).to_le_bytes());
            payload[30] = 1;
            payload[31] = 1;
            let raw = codec::encode_v2_raw(
                76,
                &payload,
                <M as mavlink_core::Message>::extra_crc(76),
                245,
                190,
                0,
            );
            self.ep.handle_datagram(&mut self.sim, 0, &raw);
            // The ack carries the unknown id: read it raw.
            let mut acks = Vec::new();
            while let Some(out) = self.ep.poll_transmit() {
                let (mut frames, mut errors) = (Vec::new(), Vec::new());
                codec::decode_datagram(&out.bytes, &mut frames, &mut errors);
                for f in frames.iter().filter(|f| f.header.message_id == 77) {
                    acks.push((
                        codec::payload_u16(&f.payload, 0) as u32,
                        codec::payload_u8(&f.payload, 2) as u32,
                        codec::payload_u8(&f.payload, 8),
                    ));
                }
            }
            assert_eq!(acks.len(), 1, "{acks:?}");
            assert_eq!(
                (acks[0].0, acks[0].2),
                (cmd, 245),
                "ack names the command and the sender"
            );
            return acks[0].1;
        }
        self.send(M::COMMAND_LONG(c::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: e(cmd),
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }));
        let acks = self.acks();
        assert_eq!(acks.len(), 1, "exactly one ack for command {cmd}: {acks:?}");
        assert_eq!(acks[0].0, cmd);
        acks[0].1
    }
}

fn requests(g: &mut Gcs) -> Vec<u16> {
    g.take(|m| match m {
        M::MISSION_REQUEST_INT(r) => Some(r.seq),
        _ => None,
    })
}

fn mission_acks(g: &mut Gcs) -> Vec<u32> {
    g.take(|m| match m {
        M::MISSION_ACK(a) => Some(a.mavtype as u32),
        _ => None,
    })
}

fn count(n: u16, t: u32) -> M {
    M::MISSION_COUNT(c::MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: e(t),
        opaque_id: 0,
    })
}

#[test]
fn heartbeat_identifies_a_px4_quadrotor_and_streams_carry_sim_time() {
    let mut g = Gcs::new(vec![]);
    g.run(3.0);
    let hbs = g.take(|m| match m {
        M::HEARTBEAT(h) => Some(h.clone()),
        _ => None,
    });
    assert!(
        hbs.len() >= 3 && hbs.len() <= 6,
        "1 Hz heartbeat: {}",
        hbs.len()
    );
    let h = &hbs[0];
    assert_eq!(h.mavtype, c::MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(h.autopilot, c::MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(h.custom_mode, 50593792, "AUTO.LOITER");
    assert_eq!(h.base_mode.bits() & 128, 0, "disarmed");
    let t = g.take(|m| match m {
        M::SYSTEM_TIME(s) => Some(s.time_boot_ms),
        _ => None,
    });
    let now_ms = g.sim.time().as_millis_u32();
    assert!(t.iter().all(|ms| *ms <= now_ms) && t.last().is_some_and(|ms| now_ms - ms <= 1000));
}

#[test]
fn commands_get_honest_acks() {
    let mut g = Gcs::new(vec![common::wp(20.0, 0.0, 10.0)]);
    assert_eq!(g.command(22, [f32::NAN; 7]), 2, "takeoff disarmed: DENIED");
    assert_eq!(
        g.command(400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        0,
        "arm: ACCEPTED"
    );
    assert_eq!(
        g.command(31337, [0.0; 7]),
        3,
        "unknown command id: UNSUPPORTED"
    );
    assert_eq!(
        g.command(511, [245.0, 1e6, 0.0, 0.0, 0.0, 0.0, 0.0]),
        0,
        "SET_MESSAGE_INTERVAL: ACCEPTED"
    );
    assert_eq!(g.command(512, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0);
    let caps = g.take(|m| match m {
        M::AUTOPILOT_VERSION(v) => Some(v.capabilities.bits()),
        _ => None,
    });
    assert!(
        caps.len() == 1 && caps[0] & 4 != 0,
        "MISSION_INT capability: {caps:?}"
    );
    // INJECT_FAILURE gated by SYS_FAILURE_EN.
    g.sim.autopilot_mut().params.sys.failure_en = 0;
    assert_eq!(
        g.command(420, [4.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        2,
        "DENIED when SYS_FAILURE_EN = 0"
    );
    g.sim.autopilot_mut().params.sys.failure_en = 1;
    assert_eq!(
        g.command(420, [101.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        3,
        "motor failures: UNSUPPORTED"
    );
    assert_eq!(
        g.command(420, [4.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        0,
        "GPS off: ACCEPTED"
    );
    g.run(2.0);
    let health = g.take(|m| match m {
        M::SYS_STATUS(s) => Some(s.onboard_control_sensors_health.bits()),
        _ => None,
    });
    assert!(
        health.last().is_some_and(|h| h & 32 == 0),
        "GPS health cleared: {health:?}"
    );
    // A command for another system is not ours: no ack.
    g.inbox.clear();
    g.send(M::COMMAND_LONG(c::COMMAND_LONG_DATA {
        command: e(400),
        target_system: 7,
        target_component: 1,
        param1: 0.0,
        ..Default::default()
    }));
    assert!(g.acks().is_empty());
    // Disarm on the ground needs no force.
    assert_eq!(g.command(400, [0.0; 7]), 0, "disarm on the ground");
}

#[test]
fn parameters_round_trip_with_types_and_bytewise_int32() {
    let mut g = Gcs::new(vec![]);
    let values = |g: &mut Gcs| {
        g.take(|m| match m {
            M::PARAM_VALUE(p) => Some((
                String::from_utf8_lossy(p.param_id.as_ref())
                    .trim_end_matches('\0')
                    .to_string(),
                p.param_value,
                p.param_type as u32,
                p.param_count,
            )),
            _ => None,
        })
    };
    g.send(M::PARAM_REQUEST_LIST(c::PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 0,
    }));
    // The list is paced (200 per second): all of it within the second.
    g.run(1.0);
    let all = values(&mut g);
    assert!(all.len() >= 60 && all.iter().all(|p| p.3 as usize == all.len()));
    for name in [
        "MIS_TAKEOFF_ALT",
        "RTL_RETURN_ALT",
        "MPC_XY_CRUISE",
        "SYS_FAILURE_EN",
        "EKF2_GPS_CTRL",
        "EKF2_EV_CTRL",
        "MPC_XY_P",
        "MC_ROLLRATE_P",
        "SIM_GPS_WRONG_E",
    ] {
        assert!(all.iter().any(|p| p.0 == name), "{name} missing");
    }
    let set = |g: &mut Gcs, name: &str, value: f32, ty: u32| {
        g.send(M::PARAM_SET(c::PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: e(ty),
        }));
        values(g)
    };
    let echo = set(&mut g, "MPC_XY_CRUISE", 7.5, 9);
    assert_eq!(
        echo,
        vec![("MPC_XY_CRUISE".to_string(), 7.5, 9, all.len() as u16)]
    );
    assert_eq!(g.sim.autopilot().params.pos.xy_cruise, 7.5, "takes effect");
    // INT32 travels bytewise in the float.
    let echo = set(&mut g, "EKF2_GPS_CTRL", f32::from_bits(0), 6);
    assert_eq!((echo[0].1.to_bits(), echo[0].2), (0, 6));
    assert_eq!(g.sim.autopilot().params.ekf.gps_ctrl, 0);
    // Wrong type or out of range: the unchanged value is echoed, with a STATUSTEXT.
    let echo = set(&mut g, "EKF2_GPS_CTRL", 7.0, 9);
    assert_eq!(echo[0].1.to_bits(), 0);
    let echo = set(&mut g, "MPC_TILTMAX_AIR", 120.0, 9);
    assert_eq!(echo[0].1, 45.0);
    assert!(!g
        .take(|m| matches!(m, M::STATUSTEXT(_)).then_some(()))
        .is_empty());
}

#[test]
fn mission_upload_survives_lost_and_duplicated_packets_and_downloads_back() {
    let mut g = Gcs::new(vec![]);
    let items: Vec<_> = (0..5)
        .map(|i| wp_item(i, 10.0 * i as f64, 5.0, 20.0))
        .collect();
    g.send(count(5, 0));
    assert_eq!(requests(&mut g), vec![0]);
    // The first reply is lost: the vehicle asks again after 250 ms.
    g.run(0.3);
    assert!(
        requests(&mut g).contains(&0),
        "re-request after a lost item"
    );
    g.send(M::MISSION_ITEM_INT(items[0].clone()));
    assert_eq!(requests(&mut g), vec![1]);
    // A duplicate of item 0 arrives: the vehicle asks for 1 again, nothing breaks.
    g.send(M::MISSION_ITEM_INT(items[0].clone()));
    assert_eq!(requests(&mut g), vec![1]);
    for it in &items[1..4] {
        g.send(M::MISSION_ITEM_INT(it.clone()));
    }
    assert!(
        mission_acks(&mut g).is_empty(),
        "no ACK before the last item"
    );
    g.send(M::MISSION_ITEM_INT(items[4].clone()));
    assert_eq!(
        mission_acks(&mut g),
        vec![0],
        "ACCEPTED after the last item"
    );
    assert_eq!(g.sim.autopilot().mission().len(), 5);
    // Download.
    g.send(M::MISSION_REQUEST_LIST(c::MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: e(0),
    }));
    let n = g.take(|m| match m {
        M::MISSION_COUNT(c) => Some(c.count),
        _ => None,
    });
    assert_eq!(n, vec![5]);
    for s in 0..5u16 {
        g.send(M::MISSION_REQUEST_INT(c::MISSION_REQUEST_INT_DATA {
            seq: s,
            target_system: 1,
            target_component: 1,
            mission_type: e(0),
        }));
        let got = g.take(|m| match m {
            M::MISSION_ITEM_INT(i) => Some(i.clone()),
            _ => None,
        });
        assert_eq!(got.len(), 1);
        assert_eq!(
            (got[0].x, got[0].y, got[0].z, got[0].seq),
            (items[s as usize].x, items[s as usize].y, 20.0, s)
        );
    }
}

#[test]
fn invalid_items_and_abandoned_uploads_leave_the_previous_mission() {
    let mut g = Gcs::new(vec![
        common::wp(30.0, 0.0, 15.0),
        common::wp(30.0, 30.0, 15.0),
    ]);
    let before = g.sim.autopilot().mission().to_vec();
    // Latitude out of range on item 1: INVALID_PARAM5_X.
    g.send(count(2, 0));
    g.send(M::MISSION_ITEM_INT(wp_item(0, 0.0, 0.0, 10.0)));
    let mut bad = wp_item(1, 0.0, 0.0, 10.0);
    bad.x = 1_900_000_000;
    g.send(M::MISSION_ITEM_INT(bad));
    assert_eq!(mission_acks(&mut g), vec![10]);
    assert_eq!(g.sim.autopilot().mission(), before.as_slice());
    // An item in a local frame (LOCAL_ENU, 4) is an unsupported frame, not a bad latitude.
    g.send(count(1, 0));
    let mut local = wp_item(0, 0.0, 0.0, 10.0);
    local.frame = e(4);
    g.send(M::MISSION_ITEM_INT(local));
    assert_eq!(mission_acks(&mut g), vec![2]);
    // A fence item inside a mission upload: UNSUPPORTED.
    g.send(count(1, 0));
    let mut fence = wp_item(0, 0.0, 0.0, 0.0);
    fence.command = c::MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION;
    fence.param1 = 5.0;
    g.send(M::MISSION_ITEM_INT(fence));
    assert_eq!(mission_acks(&mut g), vec![3]);
    // An unknown command id the dialect cannot even represent: UNSUPPORTED, not silence.
    g.send(count(1, 0));
    let mut raw = codec::encode_v2(
        &M::MISSION_ITEM_INT(wp_item(0, 0.0, 0.0, 10.0)).into(),
        245,
        190,
        9,
    );
    // Patch the command field (offset 30 in the payload) to 31000 and fix the CRC.
    raw[10 + 30] = (31000u16 & 0xFF) as u8;
    raw[10 + 31] = (31000u16 >> 8) as u8;
    let n = raw.len();
    let crc =
        mavlink_core::calculate_crc(&raw[1..n - 2], <M as mavlink_core::Message>::extra_crc(73));
    raw[n - 2..].copy_from_slice(&crc.to_le_bytes());
    g.send_raw(&raw);
    assert_eq!(mission_acks(&mut g), vec![3]);
    // An upload abandoned midway times out after 5 s; the old mission stays.
    g.send(count(3, 0));
    g.send(M::MISSION_ITEM_INT(wp_item(0, 0.0, 0.0, 10.0)));
    g.run(6.0);
    assert_eq!(g.sim.autopilot().mission(), before.as_slice());
    assert!(!g
        .take(|m| match m {
            M::STATUSTEXT(s) => String::from_utf8_lossy(s.text.as_ref())
                .contains("timed out")
                .then_some(()),
            _ => None,
        })
        .is_empty());
    // Fence upload (circle exclusion + polygon) is accepted and downloads back.
    g.send(count(4, 1));
    let mut circle = wp_item(0, 50.0, 50.0, 0.0);
    circle.command = c::MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION;
    circle.param1 = 8.0;
    circle.mission_type = c::MavMissionType::MAV_MISSION_TYPE_FENCE;
    g.send(M::MISSION_ITEM_INT(circle));
    for (k, (n, e_)) in [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)].iter().enumerate() {
        let mut v = wp_item(k as u16 + 1, *n, *e_, 0.0);
        v.command = c::MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION;
        v.param1 = 3.0;
        v.mission_type = c::MavMissionType::MAV_MISSION_TYPE_FENCE;
        g.send(M::MISSION_ITEM_INT(v));
    }
    assert_eq!(mission_acks(&mut g), vec![0]);
}

#[test]
fn garbage_and_floods_are_counted_and_the_vehicle_keeps_answering() {
    let mut g = Gcs::new(vec![]);
    let good = codec::encode_v2(
        &M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: "MPC_XY_P".into(),
        })
        .into(),
        255,
        0,
        0,
    );
    let mut bad_crc = good.clone();
    let n = bad_crc.len();
    bad_crc[n - 1] ^= 0x55;
    for k in 0..5000u32 {
        let junk: Vec<u8> = (0..(k % 300))
            .map(|i| (i.wrapping_mul(2654435761u32.wrapping_add(k)) >> 7) as u8)
            .collect();
        g.send_raw(&junk);
    }
    g.send_raw(&bad_crc);
    g.send_raw(&good[..good.len() / 2]);
    assert!(
        g.ep.stats.garbage > 1000 && g.ep.stats.bad_crc >= 1 && g.ep.stats.truncated >= 1,
        "{:?}",
        g.ep.stats
    );
    g.inbox.clear();
    // A MAVLink 1 frame from pymavlink's default (255/0) is still understood.
    g.send_raw(&codec::encode_v1(
        &M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 0,
            param_id: "MPC_XY_P".into(),
        }),
        255,
        0,
        1,
    ));
    let got = g.take(|m| matches!(m, M::PARAM_VALUE(_)).then_some(()));
    assert_eq!(got.len(), 1);
    assert!(g.ep.pending() == 0);
}

#[test]
fn a_frame_with_an_unknown_incompatibility_flag_is_dropped_and_counted() {
    // Given a PARAM_REQUEST_READ whose incompat byte is 0x02 (CRC recomputed, so only the
    // flag is wrong), when it arrives, then it is counted by cause and not answered; the same
    // frame flagged SIGNED with a 13-byte (all-zero) signature is answered (signing is not
    // configured: the signature is stepped over).
    let mut g = Gcs::new(vec![]);
    let good = codec::encode_v2(
        &M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: "MPC_XY_P".into(),
        })
        .into(),
        255,
        0,
        0,
    );
    let flagged = |flags: u8| {
        let mut f = good.clone();
        f[2] = flags;
        let n = f.len();
        let crc = codec::calculate_crc(&f[1..n - 2], <M as mavlink_core::Message>::extra_crc(20));
        f[n - 2..].copy_from_slice(&crc.to_le_bytes());
        f
    };
    g.inbox.clear();
    g.send_raw(&flagged(0x02));
    assert_eq!(g.ep.stats.unknown_incompat_flags, 1, "{:?}", g.ep.stats);
    assert!(g
        .take(|m| matches!(m, M::PARAM_VALUE(_)).then_some(()))
        .is_empty());
    let mut signed = flagged(codec::IFLAG_SIGNED);
    signed.extend([0u8; 13]);
    g.send_raw(&signed);
    assert_eq!(
        g.take(|m| matches!(m, M::PARAM_VALUE(_)).then_some(()))
            .len(),
        1
    );
}

#[test]
fn a_mission_flown_over_mavlink_reports_every_item_reached() {
    let mut g = Gcs::new(vec![
        common::wp(25.0, 0.0, 10.0),
        common::wp(25.0, 25.0, 10.0),
        common::wp(0.0, 25.0, 10.0),
    ]);
    assert_eq!(g.command(300, [0.0; 7]), 0, "MISSION_START arms and starts");
    let mut reached = Vec::new();
    for _ in 0..120 {
        g.run(1.0);
        reached.extend(g.take(|m| match m {
            M::MISSION_ITEM_REACHED(r) => Some(r.seq),
            _ => None,
        }));
        if reached.contains(&2) {
            break;
        }
    }
    assert_eq!(reached, vec![0, 1, 2]);
    let cur = g.take(|m| match m {
        M::MISSION_CURRENT(m) => Some(m.mission_state as u32),
        _ => None,
    });
    assert!(cur.contains(&3), "mission active reported: {cur:?}");
    assert_eq!(g.command(20, [0.0; 7]), 0, "RTL");
    for _ in 0..120 {
        g.run(1.0);
        if !g.sim.autopilot().armed() {
            break;
        }
    }
    assert!(!g.sim.autopilot().armed(), "landed and disarmed after RTL");
    assert!(
        g.sim.truth().pos_ned_m.xy().norm() < 3.0,
        "back home: {:?}",
        g.sim.truth().pos_ned_m
    );
}

#[test]
fn message_intervals_are_per_link_and_highres_imu_is_the_interval_mean() {
    // SET_MESSAGE_INTERVAL(HIGHRES_IMU, 10 ms) from link 0 sets link 0 only; link 1 keeps the
    // default 10 Hz. And each HIGHRES_IMU carries the mean of the IMU samples since the previous
    // one on its link: at rest its gyro noise is that of 5 samples (100 Hz from 500 Hz), not one.
    let mut sim = Simulation::new(common::config(vec![])).unwrap();
    let mut ep = VehicleEndpoint::new(2, &sim);
    // Once the IMU has sampled (before, HIGHRES_IMU has nothing to carry: UNSUPPORTED).
    while sim.time().as_secs_f64() < 0.5 {
        assert!(sim.step().is_none());
        ep.poll(&mut sim);
        while ep.poll_transmit().is_some() {}
    }
    let cmd = M::COMMAND_LONG(c::COMMAND_LONG_DATA {
        param1: 105.0,
        param2: 10_000.0,
        target_system: 1,
        target_component: 1,
        command: c::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        ..Default::default()
    });
    ep.handle_datagram(&mut sim, 0, &codec::encode_v2(&cmd.into(), 245, 190, 0));
    let mut acked = false;
    while let Some(out) = ep.poll_transmit() {
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(&out.bytes, &mut frames, &mut errors);
        for f in frames {
            if let Ok(AnyMessage::Common(M::COMMAND_ACK(a))) = f.message {
                acked |= a.result == c::MavResult::MAV_RESULT_ACCEPTED;
            }
        }
    }
    assert!(acked, "SET_MESSAGE_INTERVAL accepted");
    let mut counts = [0usize; 2];
    let mut gyro_x = Vec::new();
    let t_end = 4.0;
    while sim.time().as_secs_f64() < t_end {
        assert!(sim.step().is_none());
        ep.poll(&mut sim);
        while let Some(out) = ep.poll_transmit() {
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&out.bytes, &mut frames, &mut errors);
            for f in frames {
                if let Ok(AnyMessage::Common(M::HIGHRES_IMU(h))) = f.message {
                    for (l, n) in counts.iter_mut().enumerate() {
                        if out.goes_to(l) {
                            *n += 1;
                        }
                    }
                    if out.goes_to(0) && sim.time().as_secs_f64() > 1.0 {
                        gyro_x.push(h.xgyro as f64);
                    }
                }
            }
        }
    }
    // 3.5 s at 100 Hz and at 10 Hz.
    assert!((340..=360).contains(&counts[0]), "link 0: {counts:?}");
    assert!((33..=37).contains(&counts[1]), "link 1: {counts:?}");
    let m = gyro_x.iter().sum::<f64>() / gyro_x.len() as f64;
    let sd = (gyro_x.iter().map(|g| (g - m).powi(2)).sum::<f64>() / gyro_x.len() as f64).sqrt();
    // One sample: 0.003 rad/s; the mean of 5: 0.0013.
    assert!(sd < 0.002 && sd > 0.0008, "HIGHRES_IMU gyro scatter {sd}");
}

#[test]
fn rss_readings_turned_off_on_one_link_keep_coming_on_the_other() {
    // SET_MESSAGE_INTERVAL(RCAAPF_RSS, -1) from link 0 stops the readings there only (streams
    // are per link, as PX4's are); link 1 keeps them all.
    let mut cfg = common::config(vec![]);
    for (id, n, e) in [(1u8, 100.0, 0.0), (2, 0.0, 120.0)] {
        cfg.world.gbs.push(rcaapf_mav::world::Gbs {
            id,
            pos_ned_m: nalgebra::Vector3::new(n, e, -10.0),
            path_loss: rcaapf_mav::world::PathLoss {
                p0_dbm: -30.0,
                alpha: 2.5,
            },
        });
    }
    let mut sim = Simulation::new(cfg).unwrap();
    let mut ep = VehicleEndpoint::new(2, &sim);
    let cmd = M::COMMAND_LONG(c::COMMAND_LONG_DATA {
        param1: 52600.0,
        param2: -1.0,
        target_system: 1,
        target_component: 1,
        command: c::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        ..Default::default()
    });
    let mut counts = [0usize; 2];
    let mut readings = 0usize;
    while sim.time().as_secs_f64() < 4.0 {
        if (sim.time().as_secs_f64() - 1.0).abs() < 1e-9 {
            ep.handle_datagram(
                &mut sim,
                0,
                &codec::encode_v2(&cmd.clone().into(), 245, 190, 0),
            );
        }
        assert!(sim.step().is_none());
        let after = sim.time().as_secs_f64() > 1.0;
        if after {
            readings += sim.new_rss().len();
        }
        ep.poll(&mut sim);
        while let Some(out) = ep.poll_transmit() {
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&out.bytes, &mut frames, &mut errors);
            for f in frames {
                if after
                    && matches!(f.message, Ok(AnyMessage::Rcaapf(_)))
                    && f.header.message_id == 52600
                {
                    for (l, n) in counts.iter_mut().enumerate() {
                        if out.goes_to(l) {
                            *n += 1;
                        }
                    }
                }
            }
        }
    }
    assert!(readings > 50, "{readings} readings in 3 s");
    assert_eq!(counts, [0, readings], "link 0 off, link 1 every reading");
}

#[test]
fn ftp_requests_are_answered_at_once_by_a_server_with_no_files() {
    // Given the vehicle (no file system; MAVProxy asks for `@PARAM/param.pck` over MAVLink FTP
    // first and waited for its timeout before falling back to PARAM_REQUEST_LIST)
    let mut g = Gcs::new(vec![]);
    let caps = {
        g.send(M::COMMAND_LONG(c::COMMAND_LONG_DATA {
            command: c::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            param1: 148.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
        g.take(|m| match m {
            M::AUTOPILOT_VERSION(v) => Some(v.capabilities.bits()),
            _ => None,
        })
    };
    assert_eq!(caps.len(), 1);
    assert_eq!(caps[0] & 32, 0, "no MAV_PROTOCOL_CAPABILITY_FTP advertised");
    let ftp = |g: &mut Gcs, seq: u16, session: u8, opcode: u8, offset: u32, path: &str| {
        let mut payload = [0u8; 251];
        payload[0..2].copy_from_slice(&seq.to_le_bytes());
        payload[2] = session;
        payload[3] = opcode;
        payload[4] = path.len() as u8;
        payload[8..12].copy_from_slice(&offset.to_le_bytes());
        payload[12..12 + path.len()].copy_from_slice(path.as_bytes());
        g.inbox.clear();
        g.send(M::FILE_TRANSFER_PROTOCOL(c::FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: 1,
            target_component: 1,
            payload,
        }));
        g.take(|m| match m {
            M::FILE_TRANSFER_PROTOCOL(r) => Some((
                (r.target_system, r.target_component),
                u16::from_le_bytes([r.payload[0], r.payload[1]]),
                r.payload[2],
                r.payload[3],
                r.payload[5],
                u32::from_le_bytes([r.payload[8], r.payload[9], r.payload[10], r.payload[11]]),
                r.payload[4],
                r.payload[12],
            )),
            _ => None,
        })
    };
    // When a client opens a file, lists the root and a directory, reads, creates, resets and
    // terminates sessions, sends an unknown opcode
    // Then each gets one reply, at once: (target, seq + 1, session, ACK 128 / NAK 129,
    // req_opcode, offset echoed, size, error: FileNotFound 10, EOF 6, InvalidSession 4,
    // FileProtected 9, UnknownCommand 7)
    let to = (245, 190);
    // (seq, session, opcode, offset, path) -> (ACK/NAK, size, error)
    type Request<'a> = (u16, u8, u8, u32, &'a str);
    let cases: [(Request, (u8, u8, u8)); 8] = [
        ((7, 0, 4, 0, "@PARAM/param.pck"), (129, 1, 10)),
        ((9, 0, 3, 0, "/"), (129, 1, 6)),
        ((9, 0, 3, 0, "/fs/microsd"), (129, 1, 10)),
        ((11, 3, 5, 4096, ""), (129, 1, 4)),
        ((13, 0, 6, 0, "/x"), (129, 1, 9)),
        ((65535, 0, 2, 0, ""), (128, 0, 0)),
        ((15, 2, 1, 0, ""), (129, 1, 4)),
        ((20, 0, 99, 0, ""), (129, 1, 7)),
    ];
    for ((seq, session, opcode, offset, path), (code, size, error)) in cases {
        let want = (
            to,
            seq.wrapping_add(1),
            session,
            code,
            opcode,
            offset,
            size,
            error,
        );
        assert_eq!(
            ftp(&mut g, seq, session, opcode, offset, path),
            vec![want],
            "opcode {opcode} {path:?}"
        );
    }
    // And a reply sent to the vehicle (an ACK) is not answered
    assert_eq!(ftp(&mut g, 30, 0, 128, 0, ""), vec![]);
}

#[test]
fn frames_addressed_to_the_autopilot_are_not_forwarded_to_the_other_links() {
    // Given a companion (1, 191) on link 1 and a ground station on link 0
    let mut sim = Simulation::new(common::config(vec![])).unwrap();
    let mut ep = VehicleEndpoint::new(2, &sim);
    let from_companion = |m: M, seq: u8| codec::encode_v2(&m.into(), 1, 191, seq);
    let ack_to_autopilot = M::MISSION_ACK(c::MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let ack_to_gcs = M::MISSION_ACK(c::MISSION_ACK_DATA {
        target_system: 245,
        target_component: 190,
        ..Default::default()
    });
    let text = M::STATUSTEXT(c::STATUSTEXT_DATA {
        severity: c::MavSeverity::MAV_SEVERITY_INFO,
        text: "RCAAPF: hello".into(),
        ..Default::default()
    });
    // When it sends a MISSION_ACK to the autopilot (closing its mission download), one to
    // the ground station, and a STATUSTEXT (no target)
    let mut forwarded = Vec::new();
    for (seq, m) in [ack_to_autopilot, ack_to_gcs, text].into_iter().enumerate() {
        ep.handle_datagram(&mut sim, 1, &from_companion(m, seq as u8));
        while let Some(out) = ep.poll_transmit() {
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&out.bytes, &mut frames, &mut errors);
            for f in frames.iter().filter(|f| f.header.component_id == 191) {
                assert!(!out.goes_to(1), "a frame forwarded back to its own link");
                if out.goes_to(0) {
                    forwarded.push((f.header.message_id, f.header.sequence));
                }
            }
        }
    }
    // Then the ground station's link carries the last two, not the first (PX4's
    // forward_message keeps what is addressed to the autopilot itself; the GCS took the
    // companion's ACK for the answer to its own upload)
    assert_eq!(forwarded, vec![(47, 1), (253, 2)]);
}

#[test]
fn inject_failure_slow_with_an_acceleration_is_a_ramp_and_wrong_has_a_vertical_part() {
    let mut g = Gcs::new(vec![]);
    g.sim.autopilot_mut().params.sys.failure_en = 1;
    let set = |g: &mut Gcs, name: &str, value: f32| {
        g.send(M::PARAM_SET(c::PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: e(9),
        }));
    };
    set(&mut g, "SIM_GPS_WRONG_D", -12.0);
    assert_eq!(g.command(420, [4.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0);
    set(&mut g, "SIM_GPS_SLOW_N", 0.0);
    set(&mut g, "SIM_GPS_SLOW_E", 0.6);
    set(&mut g, "SIM_GPS_SLOW_D", 0.8);
    set(&mut g, "SIM_GPS_SLOW_ACC", 0.05);
    assert_eq!(g.command(420, [4.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0);
    let faults: Vec<GpsFault> = g.sim.faults().faults().cloned().collect();
    assert!(
        matches!(faults[0], GpsFault::Offset { down_m, .. } if down_m == -12.0),
        "{faults:?}"
    );
    // A ramp of 0.05 m/s^2 along (0, 0.6, 0.8) up to its 1 m/s.
    let GpsFault::Ramp {
        north_m_s2,
        east_m_s2,
        down_m_s2,
        max_speed_m_s,
        ..
    } = faults[1]
    else {
        panic!("{faults:?}")
    };
    assert!((max_speed_m_s - 1.0).abs() < 1e-6, "{max_speed_m_s}");
    assert!(north_m_s2.abs() < 1e-9);
    assert!((east_m_s2 - 0.03).abs() < 1e-6 && (down_m_s2 - 0.04).abs() < 1e-6);
    // SIM_GPS_SLOW_ACC 0: the constant drag.
    set(&mut g, "SIM_GPS_SLOW_ACC", 0.0);
    assert_eq!(g.command(420, [4.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0);
    let last = g.sim.faults().faults().last().cloned();
    assert!(
        matches!(last, Some(GpsFault::Drift { down_m_s, .. }) if (down_m_s - 0.8).abs() < 1e-6),
        "{last:?}"
    );
}
