//! The parameter list transfer over a link of bounded bandwidth: one transfer per link at a
//! time, paced, so that a datagram packed with PARAM_REQUEST_LIST frames neither multiplies
//! the answer nor starves the telemetry.
mod common;

use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::vehicle::endpoint::VehicleEndpoint;

/// Bytes per simulated second the link carries from the vehicle (a 512 kbit/s radio).
const LINK_BYTES_PER_S: f64 = 64_000.0;

/// A one-link vehicle whose frames reach the ground station through a FIFO of
/// [`LINK_BYTES_PER_S`], with what arrived stamped with the simulated time (µs).
struct Link {
    sim: Simulation,
    ep: VehicleEndpoint,
    budget_bytes: f64,
    last_us: u64,
    received: Vec<(u64, M)>,
    seq: u8,
}

impl Link {
    fn new() -> Self {
        let sim = Simulation::new(common::config(vec![])).unwrap();
        let ep = VehicleEndpoint::new(1, &sim);
        let last_us = sim.time().0;
        let mut l = Self {
            sim,
            ep,
            budget_bytes: 0.0,
            last_us,
            received: Vec::new(),
            seq: 0,
        };
        l.run(2.0);
        l.received.clear();
        l
    }

    fn request_list_frame(&mut self, sys: u8, comp: u8) -> Vec<u8> {
        let m = M::PARAM_REQUEST_LIST(c::PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 0,
        });
        self.seq = self.seq.wrapping_add(1);
        codec::encode_v2(&m.into(), sys, comp, self.seq)
    }

    fn deliver(&mut self, bytes: &[u8]) {
        self.ep.handle_datagram(&mut self.sim, 0, bytes);
    }

    /// Moves the frames the link's bandwidth allows from the outbox to `received`.
    fn transmit(&mut self) {
        let now = self.sim.time().0;
        self.budget_bytes += (now - self.last_us) as f64 * 1e-6 * LINK_BYTES_PER_S;
        self.last_us = now;
        // A frame goes out while the budget is positive; a long one leaves a debt that the
        // next steps pay back first.
        while self.budget_bytes > 0.0 {
            let Some(out) = self.ep.poll_transmit() else {
                break;
            };
            self.budget_bytes -= out.bytes.len() as f64;
            self.decode(now, &out.bytes);
        }
        // An idle link does not save up bandwidth for later.
        if self.ep.pending() == 0 {
            self.budget_bytes = self.budget_bytes.min(0.0);
        }
    }

    fn decode(&mut self, now: u64, bytes: &[u8]) {
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(bytes, &mut frames, &mut errors);
        assert!(errors.is_empty(), "{errors:?}");
        for f in frames {
            if let Ok(AnyMessage::Common(m)) = f.message {
                self.received.push((now, m));
            }
        }
    }

    fn run(&mut self, secs: f64) {
        let t_end = self.sim.time().as_secs_f64() + secs;
        while self.sim.time().as_secs_f64() < t_end {
            assert!(self.sim.step().is_none(), "{:?}", self.sim.outcome());
            self.ep.poll(&mut self.sim);
            self.transmit();
        }
    }

    /// (param_index, param_count) of the PARAM_VALUEs received.
    fn param_values(&self) -> Vec<(u16, u16)> {
        self.received
            .iter()
            .filter_map(|(_, m)| match m {
                M::PARAM_VALUE(p) => Some((p.param_index, p.param_count)),
                _ => None,
            })
            .collect()
    }

    fn telemetry_count(&self) -> usize {
        self.received
            .iter()
            .filter(|(_, m)| matches!(m, M::ATTITUDE(_) | M::HEARTBEAT(_)))
            .count()
    }
}

/// Asserts `values` hold each index of 0..count exactly once, all with that count.
fn assert_one_full_list(values: &[(u16, u16)]) {
    let count = values.first().expect("some PARAM_VALUE").1 as usize;
    assert!(count >= 60, "param_count {count}");
    assert!(values.iter().all(|v| v.1 as usize == count), "{values:?}");
    let mut indices: Vec<u16> = values.iter().map(|v| v.0).collect();
    indices.sort_unstable();
    assert_eq!(indices, (0..count as u16).collect::<Vec<_>>());
}

#[test]
fn a_datagram_of_500_list_requests_gets_one_list_and_keeps_the_telemetry() {
    // Given the telemetry a ground station hears in one second on a 64 kB/s link
    let mut quiet = Link::new();
    quiet.run(1.0);
    let quiet_telemetry = quiet.telemetry_count();
    assert!(quiet_telemetry >= 20, "{quiet_telemetry}");
    // When one datagram of 500 PARAM_REQUEST_LIST frames (from many sysid/compid) arrives
    let mut flooded = Link::new();
    let mut datagram = Vec::new();
    for i in 0..500u32 {
        let frame = flooded.request_list_frame((i % 250 + 1) as u8, (i % 7 + 190) as u8);
        datagram.extend_from_slice(&frame);
    }
    assert!(datagram.len() < 65_507, "fits one UDP datagram");
    flooded.deliver(&datagram);
    flooded.run(1.0);
    // Then one list's worth of PARAM_VALUE comes back within that second, each index once
    let values = flooded.param_values();
    assert!(values.len() <= 71 + 4, "{} PARAM_VALUE", values.len());
    assert_one_full_list(&values);
    // And the telemetry keeps at least 90 % of its rate.
    let telemetry = flooded.telemetry_count();
    assert!(
        telemetry * 10 >= quiet_telemetry * 9,
        "{telemetry} ATTITUDE/HEARTBEAT with the flood, {quiet_telemetry} without"
    );
}

#[test]
fn one_list_request_gets_every_parameter_once_paced_within_a_second() {
    // Given the vehicle, When a ground station asks for the parameter list once
    let mut l = Link::new();
    let frame = l.request_list_frame(255, 190);
    l.deliver(&frame);
    let t0 = l.sim.time().0;
    l.run(1.0);
    // Then every parameter comes once, param_index 0..count-1 in order, param_count right
    let values = l.param_values();
    assert_one_full_list(&values);
    let indices: Vec<u16> = values.iter().map(|v| v.0).collect();
    assert_eq!(indices, (0..values.len() as u16).collect::<Vec<_>>());
    // And paced: a few per 10 ms, not the whole list at once, all well within the second.
    let times: Vec<u64> = l
        .received
        .iter()
        .filter(|(_, m)| matches!(m, M::PARAM_VALUE(_)))
        .map(|(t, _)| t - t0)
        .collect();
    for w in 0..100u64 {
        let n = times
            .iter()
            .filter(|t| (w * 10_000..(w + 1) * 10_000).contains(*t))
            .count();
        assert!(n <= 4, "{n} PARAM_VALUE in 10 ms from {} ms", w * 10);
    }
    assert!(*times.last().unwrap() < 600_000, "{times:?}");
}

#[test]
fn a_list_request_during_a_transfer_restarts_it_from_index_0() {
    // Given a list transfer some way in
    let mut l = Link::new();
    let frame = l.request_list_frame(255, 190);
    l.deliver(&frame);
    l.run(0.1);
    let first = l.param_values();
    assert!(!first.is_empty() && first.len() < first[0].1 as usize);
    // When the ground station asks again
    let frame = l.request_list_frame(255, 190);
    l.deliver(&frame);
    l.received.clear();
    l.run(1.0);
    // Then, after what was already on its way, the list comes again from index 0, once, not
    // alongside the first transfer.
    let values = l.param_values();
    let restart = values.iter().position(|v| v.0 == 0).expect("index 0 again");
    assert!(restart <= 2, "{values:?}");
    assert_one_full_list(&values[restart..]);
}

#[test]
fn each_peer_gets_its_own_list_and_a_repeated_request_restarts_only_its_own() {
    // Given two peers of one link (1 and 2) asking for the parameter list, peer 1 asking
    // again half-way, when the transfers run, then each PARAM_VALUE goes to one peer only,
    // each peer gets every index, peer 1's restarting from 0 without touching peer 2's, and
    // all transfers together send at most 200 per second.
    let mut l = Link::new();
    let req = l.request_list_frame(255, 190);
    l.ep.handle_datagram_from(&mut l.sim, 0, 1, &req);
    l.ep.handle_datagram_from(&mut l.sim, 0, 2, &req);
    let mut got: std::collections::BTreeMap<u32, Vec<u16>> = Default::default();
    let mut per_100ms = std::collections::BTreeMap::<u64, usize>::new();
    let end = l.sim.time().0 + 1_500_000;
    let mut restarted = false;
    while l.sim.time().0 < end {
        assert!(l.sim.step().is_none());
        l.ep.poll(&mut l.sim);
        while let Some(o) = l.ep.poll_transmit() {
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&o.bytes, &mut frames, &mut errors);
            for f in frames {
                if let Ok(AnyMessage::Common(M::PARAM_VALUE(v))) = f.message {
                    let peer = o
                        .peer
                        .expect("a PARAM_VALUE of a transfer goes to one peer");
                    got.entry(peer).or_default().push(v.param_index);
                    *per_100ms.entry(l.sim.time().0 / 100_000).or_default() += 1;
                }
            }
        }
        if !restarted && got.get(&1).is_some_and(|v| v.len() == 20) {
            restarted = true;
            let req = l.request_list_frame(255, 190);
            l.ep.handle_datagram_from(&mut l.sim, 0, 1, &req);
        }
    }
    let count = got[&2].len();
    assert!(count >= 60, "{got:?}");
    assert_eq!(
        got[&2],
        (0..count as u16).collect::<Vec<_>>(),
        "peer 2 untouched"
    );
    let p1 = &got[&1];
    assert!(p1.len() > count, "{p1:?}");
    let restart = p1.iter().rposition(|i| *i == 0).unwrap();
    assert!(restart >= 19 && restart <= 21, "{p1:?}");
    assert_eq!(p1[restart..], (0..count as u16).collect::<Vec<_>>()[..]);
    // At most 20 per 100 ms (200 per second) in all, whatever the number of peers.
    assert!(per_100ms.values().all(|n| *n <= 20 + 4), "{per_100ms:?}");
}
