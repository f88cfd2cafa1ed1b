//! Vehicle timestamps at the top of the u64 range (a corrupt or hostile HIGHRES_IMU.time_usec):
//! the companion's clock takes them without its schedules wrapping around (the fuzz target
//! `companion_inbound` found the heartbeat's next time overflowing there).

use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf::companion::{Companion, CompanionConfig};
use rcaapf_mav::codec::{self, AnyMessage};

fn imu_at(time_usec: u64) -> Vec<u8> {
    codec::encode_v2(
        &M::HIGHRES_IMU(c::HIGHRES_IMU_DATA {
            time_usec,
            zacc: -9.8,
            ..Default::default()
        })
        .into(),
        1,
        1,
        0,
    )
}

fn heartbeats(c: &mut Companion) -> usize {
    let mut n = 0;
    while let Some(bytes) = c.poll_transmit() {
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(&bytes, &mut frames, &mut errors);
        n += frames
            .iter()
            .filter(|f| matches!(f.message, Ok(AnyMessage::Common(M::HEARTBEAT(_)))))
            .count();
    }
    n
}

#[test]
fn a_vehicle_clock_near_the_end_of_u64_keeps_the_heartbeat_at_most_once_a_second() {
    let mut c = Companion::new(CompanionConfig::default());
    let t0 = u64::MAX - 10;
    c.handle_datagram(&imu_at(t0));
    c.poll();
    let first = heartbeats(&mut c);
    assert!(first <= 1, "{first} heartbeats at the first poll");
    // Polls with the clock standing (no newer timestamp) or moving by a few microseconds:
    // no heartbeat is due within one second of the last.
    for k in 1..=5u64 {
        c.handle_datagram(&imu_at(t0 + k));
        c.poll();
        c.poll();
    }
    assert_eq!(
        heartbeats(&mut c),
        0,
        "a heartbeat each poll: the schedule wrapped"
    );
    assert!(c.time_s() > 1.8e13);
}
