//! Figures of one flight of [`crate::fly::fly`]: the map (obstacles, GBSs, the planned route,
//! the true, GPS-reported and estimated tracks, the replanned paths, start, goal, where the fault
//! began and where it was detected) and the RSS of each GBS over time. `rcaapf fly` writes them
//! as map.svg and rss.svg; `rcaapf report` draws the paper's Figures 5 and 10-12 with them.

use rcaapf_mav::world::World as SimWorld;
use rcaapf_sim::mission::MissionItem;
use rcaapf_sim::runner::{SimConfig, Simulation};

use super::plot::{
    colors, LineChart, MapFigure, MapLayer, Marker, MarkerKind, Series, Stroke, VLine,
};
use crate::fly::{FlyLogs, FlyReport};
use crate::plan::V2;

/// The mission's route as the autopilot flies it (NE m): home, then every item with a position,
/// the landing point last.
pub fn mission_route_ne_m(sim: &Simulation) -> Vec<V2> {
    let frame = sim.autopilot().frame();
    let home = frame.home();
    let mut route = vec![V2::zeros()];
    for it in sim.autopilot().mission() {
        if let Some(p) = it.position() {
            route.push(frame.to_ned(p.to_geo(&home)).xy());
        }
        if let MissionItem::Land {
            lat_lon_deg: Some((lat, lon)),
        } = it
        {
            route.push(
                frame
                    .to_ned(rcaapf_mav::geo::GeoPoint::new(*lat, *lon, home.alt_m))
                    .xy(),
            );
        }
    }
    route
}

/// [`mission_route_ne_m`] of the mission `config` flies (empty for a configuration the
/// simulator refuses).
pub fn config_route_ne_m(config: &SimConfig) -> Vec<V2> {
    Simulation::new(config.clone())
        .map(|sim| mission_route_ne_m(&sim))
        .unwrap_or_default()
}

/// The true position at `t_s`, interpolated along the 2 Hz track; `None` outside it.
pub fn truth_at(logs: &FlyLogs, t_s: f64) -> Option<V2> {
    let k = logs.track.iter().position(|p| p.0 >= t_s)?;
    let b = &logs.track[k];
    if k == 0 || b.0 == t_s {
        return Some(b.1);
    }
    let a = &logs.track[k - 1];
    let f = ((t_s - a.0) / (b.0 - a.0).max(1e-9)).clamp(0.0, 1.0);
    Some(a.1 + (b.1 - a.1) * f)
}

/// The map of a flight. `route_ne_m` is the planned route ([`config_route_ne_m`]); `inflation_m`
/// the clearance outline drawn around the obstacles (0 for none).
pub fn flight_map(
    title: &str,
    world: &SimWorld,
    route_ne_m: &[V2],
    logs: &FlyLogs,
    report: &FlyReport,
) -> MapFigure {
    let mut layers = Vec::new();
    if route_ne_m.len() >= 2 {
        layers.push(MapLayer {
            label: "planned route (mission)".into(),
            color: colors::GREY,
            stroke: Stroke::Dashed,
            points_ne_m: route_ne_m.to_vec(),
        });
    }
    for (k, plan) in logs.plans.iter().enumerate() {
        layers.push(MapLayer {
            label: if logs.plans.len() > 1 {
                format!("replanned path {}", k + 1)
            } else {
                "replanned path (companion)".into()
            },
            color: colors::ORANGE,
            stroke: Stroke::Dashed,
            points_ne_m: plan.clone(),
        });
    }
    layers.push(MapLayer {
        label: "GPS position as reported".into(),
        color: colors::RED,
        stroke: Stroke::Solid,
        points_ne_m: logs.track.iter().filter_map(|t| t.2).collect(),
    });
    let t_detect = report.detection_time_s;
    let estimate: Vec<V2> = logs
        .track
        .iter()
        .filter(|t| t_detect.is_some_and(|d| t.0 >= d))
        .filter_map(|t| t.3)
        .collect();
    if estimate.len() >= 2 {
        layers.push(MapLayer {
            label: "companion estimate (after alarm)".into(),
            color: colors::GREEN,
            stroke: Stroke::Solid,
            points_ne_m: estimate,
        });
    }
    layers.push(MapLayer {
        label: "true path".into(),
        color: colors::BLUE,
        stroke: Stroke::Solid,
        points_ne_m: logs.track.iter().map(|t| t.1).collect(),
    });
    let mut markers = Vec::new();
    if let Some(first) = logs.track.first() {
        markers.push(Marker {
            kind: MarkerKind::Start,
            label: "start".into(),
            pos_ne_m: first.1,
        });
    }
    if let Some(goal) = route_ne_m.last().filter(|_| route_ne_m.len() >= 2) {
        markers.push(Marker {
            kind: MarkerKind::Goal,
            label: "goal".into(),
            pos_ne_m: *goal,
        });
    }
    if let Some(p) = report.fault_onset_s.and_then(|t| truth_at(logs, t)) {
        markers.push(Marker {
            kind: MarkerKind::FaultOnset,
            label: format!(
                "fault begins ({:.1} s)",
                report.fault_onset_s.unwrap_or(0.0)
            ),
            pos_ne_m: p,
        });
    }
    if let Some(p) = t_detect.and_then(|t| truth_at(logs, t)) {
        markers.push(Marker {
            kind: MarkerKind::Detection,
            label: format!("fault detected ({:.1} s)", t_detect.unwrap_or(0.0)),
            pos_ne_m: p,
        });
    }
    if report.summary.outcome == "collision" {
        if let Some(last) = logs.track.last() {
            markers.push(Marker {
                kind: MarkerKind::Collision,
                label: "collision".into(),
                pos_ne_m: last.1,
            });
        }
    }
    MapFigure {
        title: title.to_string(),
        obstacles: world.obstacles.clone(),
        inflation_m: 0.0,
        gbs: world
            .gbs
            .iter()
            .map(|g| (format!("GBS {}", g.id), g.pos_ned_m.xy()))
            .collect(),
        layers,
        markers,
        view_ne_m: None,
    }
}

/// The RSS of each GBS over the flight (dBm against s, the paper's Figure 5), with the fault's
/// onset and its detection as vertical lines. `every` keeps one reading in `every` per GBS.
pub fn rss_chart(title: &str, logs: &FlyLogs, report: &FlyReport, every: usize) -> LineChart {
    let mut ids: Vec<u8> = logs.rss.iter().map(|r| r.1).collect();
    ids.sort_unstable();
    ids.dedup();
    let series = ids
        .iter()
        .enumerate()
        .map(|(k, id)| Series {
            label: format!("GBS {id}"),
            color: colors::CYCLE[k % colors::CYCLE.len()],
            stroke: Stroke::Solid,
            points: logs
                .rss
                .iter()
                .filter(|r| r.1 == *id)
                .step_by(every.max(1))
                .map(|r| (r.0, r.2))
                .collect(),
        })
        .collect();
    let mut vlines = Vec::new();
    if let Some(t) = report.fault_onset_s {
        vlines.push(VLine {
            label: format!("fault begins ({t:.1} s)"),
            x: t,
            color: colors::RED,
        });
    }
    if let Some(t) = report.detection_time_s {
        vlines.push(VLine {
            label: format!("fault detected ({t:.1} s)"),
            x: t,
            color: colors::BLACK,
        });
    }
    LineChart {
        title: title.to_string(),
        x_label: "time (s)".into(),
        y_label: "received signal strength (dBm)".into(),
        series,
        vlines,
        ..LineChart::default()
    }
}
