//! Flights that share their fault-free beginning: flown once to each onset and copied there.

use rcaapf_sim::runner::SimConfig;

use super::{Flight, FlyError, FlyReport, LinkImpairment};
use crate::companion::CompanionConfig;

/// Flies `config` (whose own faults, if any, act in every flight) once per fault of `faults`,
/// each flight with that one fault added: the flights share their fault-free beginning. It is
/// flown once, to the first onset, copied there (every component of the lockstep loop is plain
/// data), the copy flown on with its fault to the end, the original on to the next onset, and
/// so on. Before its onset a fault acts on nothing (the injector passes every fix through and
/// draws no random number), so each flight is, bit for bit, [`fly`](super::fly) with that fault in
/// `config.faults` (`forked_flights_are_the_flights_flown_from_the_start` checks every kind).
/// The copies fly on rayon's pool while the original goes on (so one group keeps every core
/// busy too). The reports come back in the order of `faults`, each with the compute time
/// spent on it (s): its own flight after the copy, plus an even share of the beginning (the
/// set-up of the loop, `Flight::new`, not counted).
///
/// # Errors
/// [`FlyError::Config`]: a configuration the simulator refuses; [`FlyError::Variant`]: a
/// fault it refuses, by its index; [`FlyError::Unfinished`]: a flight that did not end.
pub fn fly_forked(
    config: SimConfig,
    companion: CompanionConfig,
    goal_radius_m: f64,
    faults: &[rcaapf_sim::faults::GpsFault],
) -> Result<Vec<(FlyReport, f64)>, FlyError> {
    let recovery = companion.recovery;
    let variants: Vec<_> = faults.iter().map(|f| (f.clone(), recovery)).collect();
    fly_forked_variants(config, companion, goal_radius_m, &variants)
}

/// [`fly_forked`] with each flight's own recovery setting: `(fault, recovery)`. The companion's
/// `recovery` matters only from its first alarm on, so a copy taken before any alarm is set to
/// the variant's; one taken after an alarm (a false alarm of the beginning, or a fault of
/// `config`'s own), during a dropout's grace or after a gap has ended, flies from the start
/// instead. Either way each report is [`fly`](super::fly)'s with that fault and `recovery`
/// (`forks_with_and_without_recovery_share_the_beginning` checks both).
///
/// # Errors
/// [`FlyError::Config`]: a configuration the simulator refuses; [`FlyError::Variant`]: a
/// fault it refuses, by its index; [`FlyError::Unfinished`]: a flight that did not end.
pub fn fly_forked_variants(
    config: SimConfig,
    companion: CompanionConfig,
    goal_radius_m: f64,
    variants: &[(rcaapf_sim::faults::GpsFault, bool)],
) -> Result<Vec<(FlyReport, f64)>, FlyError> {
    fly_forked_variants_with_link(
        config,
        companion,
        goal_radius_m,
        variants,
        &LinkImpairment::default(),
    )
}

/// [`fly_forked_variants`] over in-process links impaired by `link`. The links' draws before
/// an onset are those of a flight from the start (the same datagrams, the same streams), so
/// each report is still [`fly_with_link`](super::fly_with_link)'s with that fault.
///
/// # Errors
/// As [`fly_forked_variants`].
pub fn fly_forked_variants_with_link(
    config: SimConfig,
    companion: CompanionConfig,
    goal_radius_m: f64,
    variants: &[(rcaapf_sim::faults::GpsFault, bool)],
    link: &LinkImpairment,
) -> Result<Vec<(FlyReport, f64)>, FlyError> {
    // Refused before anything flies (each copy validates its fault again).
    for (index, (f, _)) in variants.iter().enumerate() {
        rcaapf_sim::runner::validate_fault(f)
            .map_err(|error| FlyError::Variant { index, error })?;
    }
    let mut order: Vec<usize> = (0..variants.len()).collect();
    order.sort_by(|&a, &b| variants[a].0.onset_s().total_cmp(&variants[b].0.onset_s()));
    let (base_config, base_companion) = (config.clone(), companion.clone());
    let mut trunk = Flight::new(config, companion, goal_radius_m, 0.0, false)?.with_link(link);
    let mut trunk_done = false;
    let mut trunk_s = 0.0;
    let mut n_forked = 0usize;
    // One slot per flight: (report, compute s, whether it was a copy of the beginning), or why
    // it could not fly.
    type Slot = std::sync::Mutex<Option<Result<(FlyReport, f64, bool), FlyError>>>;
    let slots: Vec<Slot> = variants.iter().map(|_| Default::default()).collect();
    rayon::scope(|scope| {
        for i in order {
            let (fault, recovery) = (&variants[i].0, variants[i].1);
            let slot = &slots[i];
            // The trunk stops short of the first step at or after the onset (the step the
            // fault could first act in); a trunk that has ended carries its ending to every
            // fork.
            let t0 = std::time::Instant::now();
            while !trunk_done && trunk.next_step_time_s() < fault.onset_s() {
                trunk_done = trunk.step();
            }
            let mut fork = trunk.clone();
            trunk_s += t0.elapsed().as_secs_f64();
            let copy = fork.add_fault(fault.clone()).is_ok() && fork.set_recovery(recovery);
            // After an alarm: this one flies from the start instead.
            let flight = if copy {
                n_forked += 1;
                Ok((fork, trunk_done))
            } else {
                let mut cfg = base_config.clone();
                cfg.faults.push(fault.clone());
                let comp = CompanionConfig {
                    recovery,
                    ..base_companion.clone()
                };
                Flight::new(cfg, comp, goal_radius_m, 0.0, false)
                    .map(|f| (f.with_link(link), false))
            };
            scope.spawn(move |_| {
                let t0 = std::time::Instant::now();
                let r = flight.map(|(mut f, mut done)| {
                    while !done {
                        done = f.step();
                    }
                    (f.finish().0, t0.elapsed().as_secs_f64(), copy)
                });
                if let Ok(mut s) = slot.lock() {
                    *s = Some(r);
                }
            });
        }
    });
    // The beginning is shared by the copies; a flight from the start paid for its own.
    let share_s = trunk_s / n_forked.max(1) as f64;
    let mut reports = Vec::with_capacity(variants.len());
    for (index, s) in slots.into_iter().enumerate() {
        match s.into_inner().ok().flatten() {
            Some(Ok((r, own_s, copy))) => {
                reports.push((r, own_s + if copy { share_s } else { 0.0 }))
            }
            Some(Err(e)) => return Err(e),
            None => return Err(FlyError::Unfinished { index }),
        }
    }
    Ok(reports)
}
