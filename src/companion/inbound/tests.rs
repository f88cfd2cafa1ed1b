use super::*;
use crate::companion::CompanionConfig;

fn frame(m: M, sys: u8, comp: u8) -> Vec<u8> {
    codec::encode_v2(&m.into(), sys, comp, 0)
}

fn system_time(ms: u32) -> M {
    M::SYSTEM_TIME(c::SYSTEM_TIME_DATA {
        time_unix_usec: 0,
        time_boot_ms: ms,
    })
}

fn imu(t_us: u64) -> M {
    M::HIGHRES_IMU(c::HIGHRES_IMU_DATA {
        time_usec: t_us,
        zacc: -9.81,
        ..Default::default()
    })
}

fn close(got_s: f64, want_s: f64) {
    assert!(
        (got_s - want_s).abs() < 1e-9,
        "clock at {got_s} s, not {want_s} s"
    );
}

fn clock_jumps(comp: &mut Companion) -> Vec<(bool, f64)> {
    comp.drain_events()
        .into_iter()
        .filter_map(|e| match e.event {
            Event::ClockJump { adopted, to_s, .. } => Some((adopted, (to_s * 1e3).round() / 1e3)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_spoofed_clock_from_another_system_changes_nothing() {
    // Given a companion at vehicle time 10 s, when SYSTEM_TIME = 4e9 ms comes from system 2
    // (or from the autopilot's system but another component), then the clock stays.
    let mut comp = Companion::new(CompanionConfig::default());
    comp.handle_datagram(&frame(system_time(10_000), 1, 1));
    comp.handle_datagram(&frame(system_time(4_000_000_000), 2, 1));
    comp.handle_datagram(&frame(system_time(4_000_000_000), 1, 191));
    close(comp.time_s(), 10.0);
    assert!(clock_jumps(&mut comp).is_empty());
    // Another autopilot id configured: system 1's frames are the ones ignored.
    let mut comp = Companion::new(CompanionConfig {
        autopilot_system_id: 2,
        ..CompanionConfig::default()
    });
    comp.handle_datagram(&frame(system_time(10_000), 2, 1));
    comp.handle_datagram(&frame(system_time(20_000), 1, 1));
    close(comp.time_s(), 10.0);
}

#[test]
fn a_clock_jump_from_the_autopilot_is_reported_not_adopted() {
    // Given a companion at vehicle time 10 s, when the autopilot's SYSTEM_TIME says 4e9 ms,
    // then the clock stays at 10 s and a clock_jump (not adopted) is reported; a backward
    // jump likewise; the vehicle's own stream carries on from 10 s.
    let mut comp = Companion::new(CompanionConfig::default());
    comp.handle_datagram(&frame(system_time(10_000), 1, 1));
    comp.handle_datagram(&frame(system_time(4_000_000_000), 1, 1));
    close(comp.time_s(), 10.0);
    assert_eq!(clock_jumps(&mut comp), vec![(false, 4_000_000.0)]);
    comp.handle_datagram(&frame(system_time(10_020), 1, 1));
    close(comp.time_s(), 10.02);
    comp.handle_datagram(&frame(system_time(2_000), 1, 1));
    close(comp.time_s(), 10.02);
    assert_eq!(clock_jumps(&mut comp), vec![(false, 2.0)]);
    // An IMU sample stamped off the timeline is not used either (nor does it move the clock).
    comp.handle_datagram(&frame(imu(4_000_000_000_000), 1, 1));
    close(comp.time_s(), 10.02);
    assert_eq!(clock_jumps(&mut comp).len(), 1);
    // Small steps within the window are the clock's own.
    comp.handle_datagram(&frame(imu(14_000_000), 1, 1));
    comp.handle_datagram(&frame(system_time(13_500), 1, 1));
    close(comp.time_s(), 14.0);
    assert!(clock_jumps(&mut comp).is_empty());
}

#[test]
fn a_vehicle_that_keeps_to_a_later_timeline_is_followed() {
    // Given a companion at 10 s, when the vehicle's stream resumes at 60 s and keeps going
    // (it was silent meanwhile), then the clock adopts 60 s after CLOCK_RESYNC_COUNT stamps,
    // reporting the refusal and the adoption.
    let mut comp = Companion::new(CompanionConfig::default());
    comp.handle_datagram(&frame(system_time(10_000), 1, 1));
    for k in 0..CLOCK_RESYNC_COUNT {
        comp.handle_datagram(&frame(system_time(60_000 + 10 * k), 1, 1));
    }
    let last_s = f64::from(60_000 + 10 * (CLOCK_RESYNC_COUNT - 1)) / 1e3;
    close(comp.time_s(), last_s);
    assert_eq!(clock_jumps(&mut comp), vec![(false, 60.0), (true, last_s)]);
}

#[test]
fn a_backward_stamp_in_the_vehicles_stream_is_refused() {
    // Given a companion at 60 s, when backward stamps (1 s) interleave with the vehicle's own
    // stream, then none is adopted and no reboot is reported.
    let mut comp = Companion::new(CompanionConfig::default());
    comp.handle_datagram(&frame(system_time(60_000), 1, 1));
    for k in 0..3 * CLOCK_RESYNC_COUNT {
        comp.handle_datagram(&frame(system_time(1_000 + 10 * k), 1, 1));
        comp.handle_datagram(&frame(system_time(60_000 + 10 * k), 1, 1));
    }
    assert!(comp.time_s() > 60.0);
    let events = comp.drain_events();
    assert!(
        !events
            .iter()
            .any(|e| matches!(e.event, Event::VehicleRebooted { .. })),
        "{events:?}"
    );
}

#[test]
fn an_autopilot_reboot_rebases_the_clock_and_syncs_again() {
    // Given a companion synced to a vehicle at 60 s, when the vehicle's stamps go back to a
    // new boot (1 s on) and keep to it, then after CLOCK_RESYNC_COUNT of them it reports
    // vehicle_rebooted, its clock follows the new boot, it syncs again (connected, the
    // stream and mission requests) and its heartbeat goes out on the new clock.
    let mut comp = Companion::new(CompanionConfig::default());
    comp.handle_datagram(&frame(M::HEARTBEAT(c::HEARTBEAT_DATA::default()), 1, 1));
    comp.handle_datagram(&frame(system_time(60_000), 1, 1));
    comp.poll();
    while comp.poll_transmit().is_some() {}
    comp.drain_events();
    for k in 0..CLOCK_RESYNC_COUNT {
        comp.handle_datagram(&frame(imu(1_000_000 + 10_000 * u64::from(k)), 1, 1));
    }
    let events = comp.drain_events();
    let names: Vec<_> = events.iter().map(|e| e.event.name()).collect();
    assert_eq!(
        names,
        ["clock_jump", "vehicle_rebooted", "connected"],
        "{events:?}"
    );
    let last_s = 1.0 + 0.01 * f64::from(CLOCK_RESYNC_COUNT - 1);
    close(comp.time_s(), last_s);
    match &events[1].event {
        Event::VehicleRebooted { from_s, to_s, .. } => {
            close(*from_s, 60.0);
            close(*to_s, last_s);
        }
        e => panic!("{e:?}"),
    }
    assert_eq!(comp.phase(), crate::companion::Phase::Syncing);
    // The new boot's stream is the clock's own now.
    comp.handle_datagram(&frame(system_time(1_300), 1, 1));
    close(comp.time_s(), 1.3);
    comp.poll();
    let mut ids = Vec::new();
    while let Some(bytes) = comp.poll_transmit() {
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(&bytes, &mut frames, &mut errors);
        ids.extend(frames.iter().map(|f| f.header.message_id));
    }
    // HEARTBEAT, COMMAND_LONG (streams), PARAM_REQUEST_READ, MISSION_REQUEST_LIST.
    for id in [0, 76, 20, 43] {
        assert!(ids.contains(&id), "message {id} not sent: {ids:?}");
    }
}

#[test]
fn requests_go_to_the_configured_autopilot() {
    // Given a companion configured for autopilot 2/1, when that autopilot's HEARTBEAT
    // arrives, then the requests it sends (streams, parameters, the mission download) are
    // addressed to 2/1, none to 1/1.
    let mut comp = Companion::new(CompanionConfig {
        autopilot_system_id: 2,
        ..CompanionConfig::default()
    });
    comp.handle_datagram(&frame(M::HEARTBEAT(c::HEARTBEAT_DATA::default()), 2, 1));
    comp.poll();
    let mut targets = Vec::new();
    while let Some(bytes) = comp.poll_transmit() {
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(&bytes, &mut frames, &mut errors);
        targets.extend(
            frames
                .iter()
                .filter_map(|f| f.message.as_ref().ok().map(|m| m.target())),
        );
    }
    assert!(targets.contains(&(2, 1)), "{targets:?}");
    assert!(!targets.contains(&(1, 1)), "{targets:?}");
}

fn fence_items(n: usize) -> Vec<c::MISSION_ITEM_INT_DATA> {
    (0..n)
        .map(|i| c::MISSION_ITEM_INT_DATA {
            seq: i as u16,
            command: c::MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
            param1: 5.0,
            x: 473_977_000 + i as i32 * 1_000,
            y: 85_456_000,
            ..Default::default()
        })
        .collect()
}

#[test]
fn a_fence_above_the_planners_limit_is_reported_on_download() {
    // Given a companion, when it downloads a fence of 1,001 exclusion circles, then it
    // reports the fence too large for the planners (limit 1,000); 1,000 pass quietly.
    let mut comp = Companion::new(CompanionConfig::default());
    comp.on_download(1, fence_items(1_001));
    let too_large: Vec<(usize, usize)> = comp
        .drain_events()
        .into_iter()
        .filter_map(|e| match e.event {
            Event::FenceTooLarge { limit, points, .. } => Some((limit, points)),
            _ => None,
        })
        .collect();
    assert_eq!(too_large, vec![(1_000, 1_001)]);
    comp.on_download(1, fence_items(1_000));
    assert!(comp
        .drain_events()
        .iter()
        .all(|e| !matches!(e.event, Event::FenceTooLarge { .. })));
}
