//! The Table 1 campaign: the same seed gives the same table whatever the thread scheduling, a
//! different seed different worlds, and every returned path in it is collision-free.

use rcaapf::campaign::table1::{self, PlannerChoice, Table1Config, DENSITIES};
use rcaapf::plan::Outcome;

fn small(seed: u64) -> Table1Config {
    Table1Config {
        runs: 3,
        seed,
        planners: PlannerChoice::Both,
        ..Table1Config::default()
    }
}

/// (obstacles, run, solvable, shortest length bits, [(planner, outcome, length bits)]).
type Fingerprint = (
    usize,
    usize,
    bool,
    Option<u64>,
    Vec<(&'static str, Outcome, u64)>,
);

/// Everything but the compute times.
fn fingerprint(results: &[table1::WorldResult]) -> Vec<Fingerprint> {
    results
        .iter()
        .map(|w| {
            (
                w.n_obstacles,
                w.run,
                w.solvable,
                w.shortest_m.map(f64::to_bits),
                w.runs
                    .iter()
                    .map(|r| (r.planner, r.outcome, r.length_m.to_bits()))
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn same_seed_same_table_on_any_number_of_threads() {
    let cfg = small(5);
    let a = table1::run(&cfg, &|| {}).unwrap();
    // A one-thread pool schedules the worlds differently.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool.install(|| table1::run(&cfg, &|| {})).unwrap();
    assert_eq!(fingerprint(&a), fingerprint(&b));
    assert_eq!(a.len(), DENSITIES.len() * cfg.runs);
    let c = table1::run(&small(6), &|| {}).unwrap();
    assert_ne!(fingerprint(&a), fingerprint(&c));
}

#[test]
fn table_rows_are_consistent_and_paths_never_collide() {
    let cfg = small(5);
    let count = std::sync::atomic::AtomicUsize::new(0);
    let results = table1::run(&cfg, &|| {
        count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(
        count.into_inner(),
        results.len(),
        "progress called once per world"
    );
    let rows = table1::rows(&results);
    assert_eq!(rows.len(), 2 * DENSITIES.len());
    for r in &rows {
        assert_eq!(r.worlds, cfg.runs);
        assert!(
            r.min_clearance_m >= -1e-9,
            "{} at {}: a path collided",
            r.planner,
            r.n_obstacles
        );
        assert!(r.success_pct <= r.solvable_pct + 1e-9);
        if r.planner == "robust" {
            assert_eq!(
                r.success_on_solvable_pct, 100.0,
                "robust at {}",
                r.n_obstacles
            );
            assert!(r.mean_length_ratio.unwrap() <= 1.1);
        }
    }
    let md = table1::markdown(&rows, "paper");
    assert_eq!(md.lines().count(), 2 + DENSITIES.len());
    assert!(md.contains("| 100 | 3 | 3 |") && md.contains("50%"));
}
