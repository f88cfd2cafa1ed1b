//! Vehicle timestamps at the top of the u64 range (a corrupt or hostile HIGHRES_IMU.time_usec):
//! the companion refuses them as a bad clock (past `MAX_BOOT_US`, 10 years since boot) and its
//! schedules do not wrap around (the fuzz target `companion_inbound` found the heartbeat's next
//! time overflowing there); the first plausible timestamp then sets the clock.

use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf::companion::{Companion, CompanionConfig, Event, MAX_BOOT_US};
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
fn a_vehicle_clock_near_the_end_of_u64_is_refused_as_a_bad_clock_until_a_plausible_one_comes() {
    // Given a fresh companion, when the vehicle's first timestamps are near the end of u64,
    // then none sets the clock: each is counted as a bad clock, `bad_clock` is reported once,
    // and the heartbeat goes out at most once a second; when a plausible one (3 s) follows,
    // it sets the clock; a later absurd one is refused again and reported again.
    let mut c = Companion::new(CompanionConfig::default());
    let t0 = u64::MAX - 10;
    c.handle_datagram(&imu_at(t0));
    c.poll();
    let first = heartbeats(&mut c);
    assert!(first <= 1, "{first} heartbeats at the first poll");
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
    assert_eq!(c.time_s(), 0.0, "an absurd timestamp set the clock");
    assert_eq!(c.bad_clock_stamps(), 6);
    // Just past the bound is refused too; the bound itself is a plausible boot time.
    c.handle_datagram(&imu_at(MAX_BOOT_US + 1));
    assert_eq!(c.bad_clock_stamps(), 7);
    c.handle_datagram(&imu_at(3_000_000));
    assert_eq!(c.time_s(), 3.0);
    c.handle_datagram(&imu_at(u64::MAX));
    assert_eq!(c.time_s(), 3.0);
    assert_eq!(c.bad_clock_stamps(), 8);
    let bad: Vec<_> = c
        .drain_events()
        .into_iter()
        .filter(|e| matches!(e.event, Event::BadClock { .. }))
        .collect();
    assert_eq!(bad.len(), 2, "{bad:?}");
}
