//! Runs every section of the report and writes `results.md`, `figures/*.svg` and the README's
//! results block.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rcaapf_sim::runner::SimConfig;
use rcaapf_sim::scenario::Scenario;

use super::markdown::{readme_block, replace_block};
use super::{campaigns, detection, flights, localize, plan, ReportError, Section, Size};

/// What to run and where to write.
#[derive(Debug, Clone)]
pub struct ReportConfig {
    pub size: Size,
    /// The seed of every campaign and flight.
    pub seed: u64,
    /// `results.md` and `figures/` go here.
    pub out_dir: PathBuf,
    /// The README whose results block is rewritten; `None`: none.
    pub readme: Option<PathBuf>,
    /// Where the scenario files are (`fig12.toml` and its plan).
    pub plans_dir: PathBuf,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct ReportSummary {
    /// Every file written (results.md, the figures, the README).
    pub files: Vec<PathBuf>,
    /// Wall time of the whole run (s).
    pub wall_s: f64,
    /// Wall time of each section (title, s).
    pub section_s: Vec<(&'static str, f64)>,
}

/// The scenario of the report's flights (the paper's Figure 12 route and obstacles).
pub const FLIGHT_SCENARIO: &str = "fig12.toml";

fn load_scenario_file(path: &Path) -> Result<(String, SimConfig), ReportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::ScenarioRead {
        path: path.to_path_buf(),
        source,
    })?;
    let scenario = |source| ReportError::Scenario {
        path: path.to_path_buf(),
        source,
    };
    let s = Scenario::parse(&text).map_err(scenario)?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let cfg = s
        .to_config(|plan| std::fs::read_to_string(dir.join(plan)).map_err(|e| e.to_string()))
        .map_err(scenario)?;
    Ok((s.name, cfg))
}

fn default_scenario() -> Result<(String, SimConfig), ReportError> {
    let scenario = |source| ReportError::Scenario {
        path: PathBuf::from("mission_plans/default.toml (built in)"),
        source,
    };
    let s = Scenario::parse(crate::cli::sim::DEFAULT_SCENARIO).map_err(scenario)?;
    let cfg = s
        .to_config(|name| {
            if name == "default.plan" {
                Ok(crate::cli::sim::DEFAULT_PLAN.to_string())
            } else {
                Err(format!("{name} is not built in"))
            }
        })
        .map_err(scenario)?;
    Ok((s.name, cfg))
}

fn write(path: &Path, text: &str, files: &mut Vec<PathBuf>) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|source| ReportError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    files.push(path.to_path_buf());
    Ok(())
}

/// Runs the report.
///
/// # Errors
/// A scenario that cannot be read, a flight the simulator refuses, an unwritable output, a
/// README without its results block.
pub fn generate(cfg: &ReportConfig) -> Result<ReportSummary, ReportError> {
    let t_all = Instant::now();
    let size = cfg.size.name();
    let p = cfg.size.params();
    let seed = cfg.seed;
    let mut times: Vec<(&'static str, f64)> = Vec::new();
    let mut timed =
        |name: &'static str, t0: Instant| times.push((name, t0.elapsed().as_secs_f64()));

    let flight_path = cfg.plans_dir.join(FLIGHT_SCENARIO);
    let (fname, fcfg) = load_scenario_file(&flight_path)?;
    let default = default_scenario()?;

    let t0 = Instant::now();
    let flown = flights::fly_three(
        &fname,
        &format!("mission_plans/{FLIGHT_SCENARIO}"),
        &fcfg,
        seed,
    )?;
    let fly_s = t0.elapsed().as_secs_f64();
    let flights_sec = flights::section(&fname, &fcfg, &flown, size, seed, fly_s)?;
    timed("figures 5, 10-12 (three flights)", t0);

    let t0 = Instant::now();
    let (t1cfg, t1) = campaigns::run_table1(p.table1_runs, seed)?;
    let t1_s = t0.elapsed().as_secs_f64();
    let table1_sec = campaigns::table1_section(&t1cfg, &t1, size, t1_s)?;
    let plan_sec = plan::section(&t1cfg, &t1, size)?;
    timed("Table 1 and the planner", t0);

    let t0 = Instant::now();
    let (fccfg, fcres) = campaigns::run_faults(p.fault_runs, seed, default.clone())?;
    let fc_s = t0.elapsed().as_secs_f64();
    let faults_sec = campaigns::faults_section(&fccfg, &fcres, size, fc_s)?;
    timed("fault campaign", t0);
    let big: Vec<f64> = fcres
        .iter()
        .filter(|x| x.spec.recovery && x.spec.kind == crate::campaign::faults::FaultKind::Offset)
        .filter(|x| x.spec.magnitude >= 20.0 && x.detected())
        .filter_map(|x| x.report.detection_delay_s)
        .collect();

    let t0 = Instant::now();
    let detect_sec =
        detection::section(&default, p.detect_flights, p.detect_hours, seed, &big, size)?;
    timed("Table 2 (detection)", t0);

    let t0 = Instant::now();
    let track: Vec<(f64, crate::plan::V2)> = flown
        .last()
        .map(|f| f.logs.track.iter().map(|t| (t.0, t.1)).collect())
        .unwrap_or_default();
    // The cruise part of the track: its middle 80 %.
    let cut = track.len() / 10;
    let cruise = &track[cut..track.len() - cut];
    let altitude_down_m = flown
        .last()
        .and_then(|f| flights::cruise_down_m(&f.logs))
        .unwrap_or(-60.0);
    let points = localize::points_along(cruise, p.localize_points, altitude_down_m);
    let localize_sec = localize::section(&fname, &fcfg, &points, p.localize_trials, seed, size)?;
    timed("localization", t0);

    let sections: [&Section; 6] = [
        &table1_sec,
        &detect_sec,
        &faults_sec,
        &flights_sec,
        &localize_sec,
        &plan_sec,
    ];
    let figures_dir = cfg.out_dir.join("figures");
    std::fs::create_dir_all(&figures_dir).map_err(|source| ReportError::Write {
        path: figures_dir.clone(),
        source,
    })?;
    let mut files = Vec::new();
    for s in &sections {
        for f in &s.figures {
            write(&figures_dir.join(&f.file), &f.svg, &mut files)?;
        }
    }
    let wall_s = t_all.elapsed().as_secs_f64();
    let headline: Vec<_> = sections.iter().flat_map(|s| s.headline.clone()).collect();
    let mut md = format!(
        "# Results\n\n\
         Generated by `rcaapf report --size {size} --seed {seed}` ({build} build) in \
         {wall_s:.1} s on {} threads. Do not edit: run the command again.\n\n\
         Each section states its size, seed and the command that measures the same on its \
         own, and puts our figure beside the paper's and the physical limit. The paper is \
         Sulieman, Liu, Gursoy and Kong, \"Path Planning for UAVs Under GPS Permanent \
         Faults\" (RCA-APF).\n\n\
         | section | time s |\n|---|---:|\n",
        rayon::current_num_threads(),
        build = if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
    );
    for (name, s) in &times {
        md.push_str(&format!("| {name} | {s:.1} |\n"));
    }
    md.push_str("\n## Summary\n\n");
    md.push_str(&readme_block(&headline, size, seed, wall_s, None));
    md.push('\n');
    for s in &sections {
        md.push_str(&s.markdown);
        if !s.markdown.ends_with('\n') {
            md.push('\n');
        }
    }
    write(&cfg.out_dir.join("results.md"), &md, &mut files)?;
    if let Some(path) = &cfg.readme {
        let text = std::fs::read_to_string(path).map_err(|source| ReportError::ReadmeRead {
            path: path.clone(),
            source,
        })?;
        let out = replace_block(
            path,
            &text,
            &readme_block(&headline, size, seed, wall_s, Some("docs/results.md")),
        )?;
        write(path, &out, &mut files)?;
    }
    Ok(ReportSummary {
        files,
        wall_s,
        section_s: times,
    })
}
