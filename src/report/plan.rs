//! The report's planner section: the paths of the Table 1 campaign against the shortest
//! collision-free path ([`crate::plan::exact::shortest_length_m`], A* on the tangent graph), and
//! the paper's Figure 9 (two generated worlds, 25 and 75 obstacles, with both planners' paths).

use crate::campaign::table1::{self, Table1Config, WorldResult};
use crate::plan::{apf::ApfPlanner, exact, robust::RobustPlanner, Planner};

use super::markdown::{opt, table};
use super::plot::{
    colors, line_chart_svg, map_svg, LineChart, MapFigure, MapLayer, Marker, MarkerKind, Series,
    Stroke,
};
use super::{Figure, Headline, ReportError, Section};

/// The obstacle counts of the paper's Figure 9.
pub const FIG9_COUNTS: [usize; 2] = [25, 75];

fn fig9_map(cfg: &Table1Config, n: usize) -> Result<(MapFigure, String), ReportError> {
    let g = table1::generate(&cfg.params, cfg.seed, n, 0)?;
    let (s, e) = (g.start_ne_m, g.goal_ne_m);
    let shortest = exact::shortest_length_m(&g.world, s, e).ok().flatten();
    let mut layers = Vec::new();
    let mut note = Vec::new();
    for (planner, label, color, dashed) in [
        (
            &ApfPlanner::default() as &dyn Planner,
            "paper's planner (APF)",
            colors::ORANGE,
            false,
        ),
        (
            &RobustPlanner::default() as &dyn Planner,
            "robust planner",
            colors::BLUE,
            true,
        ),
    ] {
        if let Ok(plan) = planner.plan(&g.world, s, e) {
            let flown = if planner.name() == "paper" {
                &plan.path
            } else {
                &plan.waypoints
            };
            let len = crate::plan::polyline_length_m(flown);
            note.push(format!(
                "{label}: {} after {len:.1} m",
                plan.outcome.as_str()
            ));
            layers.push(MapLayer {
                label: format!("{label}: {}", plan.outcome.as_str()),
                color,
                stroke: if dashed {
                    Stroke::Dashed
                } else {
                    Stroke::Solid
                },
                points_ne_m: flown.clone(),
            });
        }
    }
    note.push(format!(
        "shortest collision-free path: {} m",
        opt(shortest, 1)
    ));
    let a = cfg.params.area;
    let fig = MapFigure {
        title: format!("Fig. 9: {n} obstacles (world 0, seed {})", cfg.seed),
        obstacles: g.world.obstacles().to_vec(),
        inflation_m: cfg.params.inflation.total_m(),
        gbs: g
            .gbs_ne_m
            .iter()
            .enumerate()
            .map(|(k, p)| (format!("GBS {}", k + 1), *p))
            .collect(),
        layers,
        markers: vec![
            Marker {
                kind: MarkerKind::Start,
                label: "start".into(),
                pos_ne_m: s,
            },
            Marker {
                kind: MarkerKind::Goal,
                label: "goal".into(),
                pos_ne_m: e,
            },
        ],
        view_ne_m: Some((
            crate::plan::V2::new(a.north_min_m - 8.0, a.east_min_m - 8.0),
            crate::plan::V2::new(a.north_max_m + 8.0, a.east_max_m + 8.0),
        )),
    };
    Ok((fig, note.join("; ")))
}

/// The section, from the Table 1 campaign's results.
///
/// # Errors
/// [`ReportError::World`] or [`ReportError::Plot`].
pub fn section(
    cfg: &Table1Config,
    results: &[WorldResult],
    size: &str,
) -> Result<Section, ReportError> {
    let rows = table1::rows(results);
    let command = format!(
        "rcaapf campaign table1 --runs {} --seed {}",
        cfg.runs, cfg.seed
    );
    let bench = format!(
        "rcaapf bench plan --worlds {} --seed {}",
        cfg.runs, cfg.seed
    );
    let mut md = format!(
        "## Planner against the shortest path\n\n\
         Size `{size}`: the worlds of Table 1 ({} per obstacle count, seed {}). Command: \
         `{command}` (its CSV has the length of every path and of the shortest one); compute \
         times on one core: `{bench}`.\n\n\
         The limit is the shortest path with the same clearance, found exactly (A* on the \
         tangent graph of the inflated obstacles, which contains every shortest path: Lee and \
         Preparata 1984). A ratio of 1.000 is optimal; the paper's planner moves on a grid of \
         eight directions, so its paths are longer even where it arrives.\n\n",
        cfg.runs, cfg.seed
    );
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.n_obstacles.to_string(),
                r.planner.to_string(),
                format!("{:.1} %", r.success_pct),
                opt(r.mean_length_ratio, 3),
                opt(r.max_length_ratio, 3),
                format!("{:.2}", r.mean_compute_ms),
            ]
        })
        .collect();
    md.push_str(&table(
        &[
            "obstacles",
            "planner",
            "reached",
            "length / shortest, mean",
            "length / shortest, max",
            "compute ms, mean",
        ],
        "rlrrrr",
        &body,
    ));
    let series_of = |planner: &str, label: &str, color, stroke| Series {
        label: label.into(),
        color,
        stroke,
        points: rows
            .iter()
            .filter(|r| r.planner == planner)
            .filter_map(|r| r.mean_length_ratio.map(|m| (r.n_obstacles as f64, m)))
            .collect(),
    };
    let series = vec![
        series_of(
            "paper",
            "paper's planner (APF)",
            colors::ORANGE,
            Stroke::SolidWithDots,
        ),
        series_of(
            "robust",
            "robust planner",
            colors::BLUE,
            Stroke::SolidWithDots,
        ),
        Series {
            label: "limit: shortest path".into(),
            color: colors::BLACK,
            stroke: Stroke::Dashed,
            points: vec![(0.0, 1.0), (110.0, 1.0)],
        },
    ];
    let y_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(1.05f64, f64::max);
    let chart = LineChart {
        title: "Path length against the shortest path".into(),
        x_label: "obstacles in the 100 m x 100 m area (count)".into(),
        y_label: "path length / shortest length (m/m, mean)".into(),
        series,
        x_range: Some((0.0, 110.0)),
        y_range: Some((0.99, y_max + 0.02)),
        y_decimals: 2,
        ..LineChart::default()
    };
    md.push_str(
        "\n![Length ratio against obstacle count](figures/plan_length_ratio.svg)\n\n*Mean \
         length over the shortest length, over the worlds each planner reached.*\n\n",
    );
    let mut figures = vec![Figure {
        file: "plan_length_ratio.svg".into(),
        svg: line_chart_svg(&chart)?,
    }];
    for n in FIG9_COUNTS {
        let (fig, note) = fig9_map(cfg, n)?;
        let file = format!("fig9_{n}_obstacles.svg");
        md.push_str(&format!(
            "![Fig. 9, {n} obstacles](figures/{file})\n\n*Fig. 9, {n} obstacles: both \
             planners on world 0 of the campaign, obstacles with their clearance outline \
             (vehicle radius + margin) dashed. {note}.*\n\n"
        ));
        figures.push(Figure {
            file,
            svg: map_svg(&fig)?,
        });
    }
    let mean_of = |planner: &str| -> Option<f64> {
        let v: Vec<f64> = rows
            .iter()
            .filter(|r| r.planner == planner)
            .filter_map(|r| r.mean_length_ratio)
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    Ok(Section {
        markdown: md,
        figures,
        headline: vec![Headline {
            quantity: "path length / shortest path (robust / paper's planner)".into(),
            ours: format!(
                "{} / {}",
                opt(mean_of("robust"), 3),
                opt(mean_of("paper"), 3)
            ),
            paper: "-".into(),
            limit: "1.000 (exact shortest path)".into(),
            command,
        }],
    })
}
