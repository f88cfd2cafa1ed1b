//! The vehicle's mission protocol when the MISSION_ACK of an upload is lost: the ground
//! station repeats its last item, or its MISSION_COUNT, and still ends with the ACK; the
//! mission the vehicle holds stays the one uploaded. And its timeouts at a run's speed: the
//! ground station's wall-clock seconds, times the speed in simulated time.
mod common;

use common::{e, wp_item};
use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::vehicle::endpoint::{EndpointConfig, EndpointConfigError, VehicleEndpoint};

/// A ground station on link 0 that sees every mission-protocol reply (nothing is lost unless
/// a test throws it away).
struct Gcs {
    sim: Simulation,
    ep: VehicleEndpoint,
    seq: u8,
    inbox: Vec<M>,
}

impl Gcs {
    fn new(mission: Vec<rcaapf_sim::mission::MissionItem>) -> Self {
        Self::at_speed(mission, None)
    }

    /// With the endpoint of [`EndpointConfig`] at `speed`, or of [`VehicleEndpoint::new`].
    fn at_speed(mission: Vec<rcaapf_sim::mission::MissionItem>, speed: Option<f64>) -> Self {
        let sim = Simulation::new(common::config(mission)).unwrap();
        let ep = match speed {
            Some(speed) => {
                VehicleEndpoint::with_config(EndpointConfig { links: 1, speed }, &sim).unwrap()
            }
            None => VehicleEndpoint::new(1, &sim),
        };
        let mut g = Self {
            sim,
            ep,
            seq: 0,
            inbox: Vec::new(),
        };
        g.run(1.0);
        g.inbox.clear();
        g
    }

    fn send_as(&mut self, sys: u8, comp: u8, m: M) {
        let bytes = codec::encode_v2(&m.into(), sys, comp, self.seq);
        self.seq = self.seq.wrapping_add(1);
        self.ep.handle_datagram(&mut self.sim, 0, &bytes);
        self.drain();
    }

    fn send(&mut self, m: M) {
        self.send_as(245, 190, m);
    }

    fn drain(&mut self) {
        while let Some(out) = self.ep.poll_transmit() {
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&out.bytes, &mut frames, &mut errors);
            assert!(errors.is_empty(), "{errors:?}");
            for f in frames {
                if let Ok(AnyMessage::Common(m)) = f.message {
                    self.inbox.push(m);
                }
            }
        }
    }

    fn run(&mut self, secs: f64) {
        let t_end = self.sim.time().as_secs_f64() + secs;
        while self.sim.time().as_secs_f64() < t_end {
            assert!(self.sim.step().is_none());
            self.ep.poll(&mut self.sim);
            self.drain();
        }
    }

    /// The MISSION_ACK results received since the last call.
    fn acks(&mut self) -> Vec<u32> {
        let mut out = Vec::new();
        self.inbox.retain(|m| match m {
            M::MISSION_ACK(a) => {
                out.push(a.mavtype as u32);
                false
            }
            _ => true,
        });
        out
    }

    /// The MISSION_REQUEST_INT sequence numbers received since the last call.
    fn requests(&mut self) -> Vec<u16> {
        let mut out = Vec::new();
        self.inbox.retain(|m| match m {
            M::MISSION_REQUEST_INT(r) => {
                out.push(r.seq);
                false
            }
            _ => true,
        });
        out
    }

    /// Uploads `items` as the mission, answering each request; returns the ACKs that came.
    fn upload(&mut self, items: &[c::MISSION_ITEM_INT_DATA]) -> Vec<u32> {
        self.send(count(items.len() as u16));
        for it in items {
            assert_eq!(self.requests(), vec![it.seq]);
            self.send(M::MISSION_ITEM_INT(it.clone()));
        }
        self.acks()
    }
}

fn count(n: u16) -> M {
    M::MISSION_COUNT(c::MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: e(0),
        opaque_id: 0,
    })
}

fn items(n: u16) -> Vec<c::MISSION_ITEM_INT_DATA> {
    (0..n)
        .map(|i| wp_item(i, 10.0 * i as f64, 5.0, 20.0))
        .collect()
}

#[test]
fn a_repeated_last_item_after_a_lost_ack_gets_the_ack_again() {
    let mut g = Gcs::new(vec![common::wp(30.0, 0.0, 15.0)]);
    let list = items(3);
    // The ACK of the upload is lost on its way: the ground station never sees it.
    let lost = g.upload(&list);
    assert_eq!(lost, vec![0]);
    let uploaded = g.sim.autopilot().mission().to_vec();
    assert_eq!(uploaded.len(), 3);
    // It repeats its last item: ACCEPTED again, nothing requested, the mission as uploaded.
    g.send(M::MISSION_ITEM_INT(list[2].clone()));
    assert_eq!(g.acks(), vec![0], "a second ACCEPTED");
    assert!(g.requests().is_empty());
    assert_eq!(g.sim.autopilot().mission(), uploaded.as_slice());
    // And once more (that ACK lost too).
    g.send(M::MISSION_ITEM_INT(list[2].clone()));
    assert_eq!(g.acks(), vec![0]);
    // An earlier item, or the last one from another system: not an upload of ours, ignored.
    g.send(M::MISSION_ITEM_INT(list[1].clone()));
    g.send_as(246, 190, M::MISSION_ITEM_INT(list[2].clone()));
    assert!(g.acks().is_empty());
    assert_eq!(g.sim.autopilot().mission(), uploaded.as_slice());
}

#[test]
fn a_repeated_last_item_of_a_rejected_upload_gets_the_same_rejection() {
    let mut g = Gcs::new(vec![common::wp(30.0, 0.0, 15.0)]);
    let before = g.sim.autopilot().mission().to_vec();
    let mut list = items(2);
    list[1].x = 1_900_000_000; // latitude out of range: INVALID_PARAM5_X
    assert_eq!(g.upload(&list), vec![10]);
    g.send(M::MISSION_ITEM_INT(list[1].clone()));
    assert_eq!(g.acks(), vec![10]);
    assert_eq!(g.sim.autopilot().mission(), before.as_slice());
}

#[test]
fn a_repeated_count_after_a_lost_ack_uploads_again_and_gets_the_ack() {
    let mut g = Gcs::new(vec![common::wp(30.0, 0.0, 15.0)]);
    let list = items(4);
    assert_eq!(g.upload(&list), vec![0]);
    let uploaded = g.sim.autopilot().mission().to_vec();
    // The ACK was lost; the ground station starts over with MISSION_COUNT: the vehicle asks
    // for every item again and ACCEPTs; the mission is the same list.
    assert_eq!(g.upload(&list), vec![0]);
    assert_eq!(g.sim.autopilot().mission(), uploaded.as_slice());
    // Its MISSION_COUNT repeated before the first item: item 0 asked for again.
    g.send(count(4));
    g.send(count(4));
    assert_eq!(g.requests(), vec![0, 0]);
    for it in &list {
        g.send(M::MISSION_ITEM_INT(it.clone()));
    }
    assert_eq!(g.acks(), vec![0]);
    assert_eq!(g.sim.autopilot().mission(), uploaded.as_slice());
}

/// When an upload of a one-item mission left unanswered is re-requested, and when it is
/// abandoned (simulated seconds after its MISSION_COUNT, to the 10 ms).
fn retry_and_abort_s(speed: Option<f64>) -> (f64, f64) {
    let mut g = Gcs::at_speed(vec![common::wp(30.0, 0.0, 15.0)], speed);
    let before = g.sim.autopilot().mission().to_vec();
    let t0 = g.sim.time().as_secs_f64();
    g.send(count(2));
    assert_eq!(g.requests(), vec![0]);
    let (mut retry, mut abort) = (None, None);
    while abort.is_none() {
        g.run(0.01);
        let t = g.sim.time().as_secs_f64() - t0;
        assert!(t < 100.0, "never abandoned");
        if retry.is_none() && !g.requests().is_empty() {
            retry = Some(t);
        }
        let timed_out = g.inbox.iter().any(|m| {
            matches!(m, M::STATUSTEXT(s)
                if String::from_utf8_lossy(s.text.as_ref()).contains("timed out"))
        });
        if timed_out {
            abort = Some(t);
        }
        g.inbox.clear();
    }
    assert_eq!(g.sim.autopilot().mission(), before.as_slice());
    (retry.unwrap(), abort.unwrap())
}

#[test]
fn upload_timeouts_are_wall_clock_times_the_speed_in_simulated_time() {
    let near = |a: f64, b: f64| (a - b).abs() <= 0.02;
    // In-process (speed 1): 250 ms and 5 s of simulated time, as `new` gives.
    let (retry, abort) = retry_and_abort_s(None);
    assert!(near(retry, 0.25) && near(abort, 5.0), "{retry} {abort}");
    assert_eq!(retry_and_abort_s(Some(1.0)), (retry, abort));
    // At 5x real time: a ground station's 250 ms and 5 s are 1.25 s and 25 s simulated.
    let (retry, abort) = retry_and_abort_s(Some(5.0));
    assert!(near(retry, 1.25) && near(abort, 25.0), "{retry} {abort}");
    // Slower than real time: shorter in simulated time.
    let (retry, abort) = retry_and_abort_s(Some(0.5));
    assert!(near(retry, 0.125) && near(abort, 2.5), "{retry} {abort}");
}

#[test]
fn an_unpaced_run_neither_re_requests_nor_abandons_an_upload() {
    let mut g = Gcs::at_speed(vec![common::wp(30.0, 0.0, 15.0)], Some(f64::INFINITY));
    let list = items(2);
    g.send(count(2));
    assert_eq!(g.requests(), vec![0]);
    g.run(30.0);
    assert!(g.requests().is_empty());
    // The ground station's own retry drives it on.
    g.send(M::MISSION_ITEM_INT(list[0].clone()));
    assert_eq!(g.requests(), vec![1]);
    g.send(M::MISSION_ITEM_INT(list[1].clone()));
    assert_eq!(g.acks(), vec![0]);
}

#[test]
fn a_speed_that_is_not_a_positive_number_is_refused() {
    let sim = Simulation::new(common::config(vec![common::wp(30.0, 0.0, 15.0)])).unwrap();
    for speed in [0.0, -1.0, f64::NAN] {
        let err = VehicleEndpoint::with_config(EndpointConfig { links: 1, speed }, &sim)
            .err()
            .expect("refused");
        assert!(matches!(err, EndpointConfigError::Speed { .. }));
        assert!(err.to_string().contains("must be > 0"), "{err}");
    }
}

fn fence_count(n: u16) -> M {
    M::MISSION_COUNT(c::MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: e(1),
        opaque_id: 0,
    })
}

#[test]
fn a_geofence_above_the_planners_limit_is_refused_for_lack_of_space() {
    // Given a vehicle, when a ground station announces a geofence of one item more than the
    // planners' limit of circles and vertices, then the upload is refused with
    // MAV_MISSION_NO_SPACE before any item is asked for; at the limit it starts.
    let mut g = Gcs::new(Vec::new());
    let limit = rcaapf_sim::vehicle::transfer::MAX_FENCE_ITEMS;
    assert_eq!(limit as usize, rcaapf_mav::world::MAX_OBSTACLE_POINTS);
    g.send(fence_count(limit + 1));
    assert_eq!(g.acks(), vec![4], "MAV_MISSION_NO_SPACE");
    assert!(g.requests().is_empty());
    g.send(fence_count(limit));
    assert!(g.acks().is_empty());
    assert_eq!(g.requests(), vec![0]);
}
