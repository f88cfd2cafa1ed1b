//! A sweep: the fault campaign flown at every point of a grid of companion settings
//! (`rcaapf campaign sweep --set KEY=V1,V2,...`), each point on the same draws.
//!
//! A `--set` key is a dotted key of the companion's settings file
//! ([`crate::companion::config`]), its values TOML values. A point's settings are the base file
//! (or the defaults) with the point's values written into it, read by the settings file's own
//! parser, so a point flies exactly what `rcaapf campaign faults --companion-config FILE` flies
//! with that file; a key or value the file would refuse is refused here, naming the flag.
//!
//! Each point's table row ([`SweepRow`]) is computed from its missions' stored outcomes
//! ([`FaultOutcome`]), so a sweep, a resumed sweep and merged shards give the same table.

use std::fmt::Write;

use crate::campaign::faults as fc;
use crate::campaign::records::FaultOutcome;
use crate::companion::config::{self, ParseError};
use crate::companion::CompanionConfig;
use crate::report::plot::{colors, LineChart, Series, Stroke};

/// Why a sweep's grid was refused; each names the `--set` flag and its key.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("--set: at least one KEY=V1,V2,... is needed (a key of the companion's settings file, docs/companion.md)")]
    NoSet,
    #[error("--set {arg:?}: expected KEY=V1,V2,... (KEY a dotted key of the companion's settings file, e.g. recovery_nav.rss_gate_sd; values TOML values)")]
    Syntax { arg: String },
    #[error("--set {key}: {segment:?} is not a bare TOML key (letters, digits, '_' and '-', joined by '.')")]
    BadKey { key: String, segment: String },
    #[error("--set {key}: given twice (list every value of a key in one --set)")]
    Duplicate { key: String },
    #[error("--set {key}: {prefix} is a value in the base settings, not a table")]
    NotATable { key: String, prefix: String },
    #[error("--set recovery: the campaign sets it per mission (recovery on; --no-recovery-too adds off); sweep another key")]
    Recovery,
    #[error("--set {key}={value}: not a TOML value (a number, true or false, a quoted string): {}", .error.message())]
    NotAValue {
        key: String,
        value: String,
        error: Box<toml::de::Error>,
    },
    /// The settings file's parser refused a value (or, `value` naming several `KEY=V`, a
    /// point's combination of them): its error names the key and the allowed range.
    #[error("--set {value}: {error}")]
    Invalid {
        value: String,
        error: Box<ParseError>,
    },
    #[error("--set: the settings cannot be written as TOML: {0}")]
    Write(#[from] toml::ser::Error),
}

/// One swept key and its values (as given, and parsed).
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub key: String,
    pub values: Vec<(String, toml::Value)>,
}

/// One point of the grid: its value's index on every axis, its settings.
#[derive(Debug, Clone)]
pub struct Point {
    pub index: usize,
    /// The values' text, one per axis.
    pub values: Vec<String>,
    /// The settings file that flies it (the base with the values written in).
    pub toml: String,
    pub companion: CompanionConfig,
}

/// Splits at the commas outside brackets, braces and quotes.
fn split_values(text: &str) -> Vec<String> {
    let (mut out, mut cur) = (Vec::new(), String::new());
    let (mut depth, mut quote) = (0i32, None::<char>);
    for c in text.chars() {
        match (quote, c) {
            (Some(q), _) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '"' | '\'') => quote = Some(c),
            (None, '[' | '{') => depth += 1,
            (None, ']' | '}') => depth -= 1,
            (None, ',') if depth == 0 => {
                out.push(std::mem::take(&mut cur).trim().to_string());
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    out.push(cur.trim().to_string());
    out
}

/// Parses one `--set KEY=V1,V2,...`.
///
/// # Errors
/// [`SweepError`] naming the flag: no `=`, an empty key or value, a key that is not a dotted
/// bare key, `recovery`, a value that is not a TOML value.
pub fn parse_set(arg: &str) -> Result<Axis, SweepError> {
    let syntax = || SweepError::Syntax {
        arg: arg.to_string(),
    };
    let (key, values) = arg.split_once('=').ok_or_else(syntax)?;
    let key = key.trim().to_string();
    if key.is_empty() {
        return Err(syntax());
    }
    for segment in key.split('.') {
        let bare = !segment.is_empty()
            && segment
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !bare {
            return Err(SweepError::BadKey {
                key: key.clone(),
                segment: segment.to_string(),
            });
        }
    }
    if key == "recovery" {
        return Err(SweepError::Recovery);
    }
    let mut out = Vec::new();
    for text in split_values(values) {
        if text.is_empty() {
            return Err(syntax());
        }
        let not_a_value = |error| SweepError::NotAValue {
            key: key.clone(),
            value: text.clone(),
            error: Box::new(error),
        };
        let mut doc: toml::Table = toml::from_str(&format!("v = {text}")).map_err(not_a_value)?;
        let value = match (doc.len(), doc.remove("v")) {
            (1, Some(v)) => v,
            _ => return Err(syntax()),
        };
        out.push((text, value));
    }
    Ok(Axis { key, values: out })
}

/// `table` with `value` written at the dotted `key` (tables created as needed).
fn with_value(
    table: &toml::Table,
    key: &str,
    value: &toml::Value,
) -> Result<toml::Table, SweepError> {
    let mut out = table.clone();
    let parts: Vec<&str> = key.split('.').collect();
    let mut t = &mut out;
    for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = t
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = match entry {
            toml::Value::Table(inner) => inner,
            _ => {
                return Err(SweepError::NotATable {
                    key: key.to_string(),
                    prefix: parts[..=i].join("."),
                })
            }
        };
    }
    t.insert(parts[parts.len() - 1].to_string(), value.clone());
    Ok(out)
}

/// The settings file text of `table` and what the settings parser reads from it; `label`
/// names the values in an error.
fn settings_of(table: &toml::Table, label: &str) -> Result<(String, CompanionConfig), SweepError> {
    let text = toml::to_string(table)?;
    let companion = config::parse(&text).map_err(|error| SweepError::Invalid {
        value: label.to_string(),
        error: Box::new(error),
    })?;
    Ok((text, companion))
}

/// The grid of `axes` over the base settings `base` (the base file's table, empty for the
/// defaults): every point of the cartesian product, the last axis varying fastest.
///
/// # Errors
/// [`SweepError`]: no axis, a key given twice, a value the settings file refuses (each value
/// is tried alone over the base first, so the error names it), a point whose combination is
/// refused (a key that needs a switch another value turns off).
pub fn grid(base: &toml::Table, axes: &[Axis]) -> Result<Vec<Point>, SweepError> {
    if axes.is_empty() {
        return Err(SweepError::NoSet);
    }
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.key == a.key) {
            return Err(SweepError::Duplicate { key: a.key.clone() });
        }
    }
    for a in axes {
        for (text, value) in &a.values {
            match settings_of(
                &with_value(base, &a.key, value)?,
                &format!("{}={text}", a.key),
            ) {
                // May be switched on by another axis: judged per point.
                Err(SweepError::Invalid { error, .. })
                    if matches!(*error, ParseError::NeedsSwitch { .. }) => {}
                other => {
                    other?;
                }
            }
        }
    }
    let n: usize = axes.iter().map(|a| a.values.len()).product();
    let mut points = Vec::with_capacity(n);
    for index in 0..n {
        let mut rest = index;
        let mut picks = vec![0; axes.len()];
        for (k, a) in axes.iter().enumerate().rev() {
            picks[k] = rest % a.values.len();
            rest /= a.values.len();
        }
        let mut table = base.clone();
        let mut labels = Vec::new();
        for (a, &p) in axes.iter().zip(&picks) {
            table = with_value(&table, &a.key, &a.values[p].1)?;
            labels.push(format!("{}={}", a.key, a.values[p].0));
        }
        let (toml, companion) = settings_of(&table, &labels.join(" --set "))?;
        points.push(Point {
            index,
            values: axes
                .iter()
                .zip(&picks)
                .map(|(a, &p)| a.values[p].0.clone())
                .collect(),
            toml,
            companion,
        });
    }
    Ok(points)
}

/// One row of the sweep's table: one point, recovery on or off.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    pub point: usize,
    pub values: Vec<String>,
    pub recovery: bool,
    pub missions: usize,
    /// Landed within the goal radius with no collision.
    pub home: usize,
    pub success_pct: f64,
    /// 95 % Wilson interval of the success rate, the runs as clusters (%, low and high), and
    /// its design effect ([`fc::clustered_wilson_interval`]).
    pub wilson_pct: (f64, f64),
    pub design_effect: f64,
    pub collisions: usize,
    /// First alarm at or after the onset.
    pub detected: usize,
    pub detected_pct: f64,
    /// Median detection delay over the detected missions (s).
    pub delay_median_s: Option<f64>,
    /// Missions whose first alarm came before the fault's onset (every draw has a fault, so
    /// these are the campaign's false alarms).
    pub false_alarms: usize,
    pub false_alarm_pct: f64,
}

/// The rows of point `point` (values `values`) from its missions: recovery on, then off if
/// flown.
pub fn rows(point: usize, values: &[String], missions: &[FaultOutcome]) -> Vec<SweepRow> {
    let mut out = Vec::new();
    for recovery in [true, false] {
        let rs: Vec<&FaultOutcome> = missions.iter().filter(|m| m.recovery == recovery).collect();
        if rs.is_empty() {
            continue;
        }
        let n = rs.len();
        let pct = |k: usize| 100.0 * k as f64 / n as f64;
        let home = rs.iter().filter(|m| m.reached_goal).count();
        let mut by_run: std::collections::BTreeMap<usize, (usize, usize)> = Default::default();
        for m in &rs {
            let c = by_run.entry(m.run).or_default();
            c.0 += usize::from(m.reached_goal);
            c.1 += 1;
        }
        let clusters: Vec<(usize, usize)> = by_run.into_values().collect();
        let (lo, hi, deff) = fc::clustered_wilson_interval(&clusters, 1.96).unwrap_or_default();
        let delays: Vec<f64> = rs
            .iter()
            .filter(|m| m.detected())
            .filter_map(|m| m.detection_delay_s)
            .collect();
        let detected = rs.iter().filter(|m| m.detected()).count();
        let false_alarms = rs.iter().filter(|m| m.early_alarm()).count();
        out.push(SweepRow {
            point,
            values: values.to_vec(),
            recovery,
            missions: n,
            home,
            success_pct: pct(home),
            wilson_pct: (100.0 * lo, 100.0 * hi),
            design_effect: deff,
            collisions: rs.iter().filter(|m| m.collision).count(),
            detected,
            detected_pct: pct(detected),
            delay_median_s: fc::median(&delays),
            false_alarms,
            false_alarm_pct: pct(false_alarms),
        });
    }
    out
}

/// A CSV cell: quoted when it holds a comma or a quote.
fn cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_default()
}

/// The sweep's CSV (`sweep.csv`): a header (`point`, the keys, then the figures), one line per
/// row.
pub fn csv(keys: &[String], rows: &[SweepRow]) -> String {
    let mut s = String::from("point");
    for k in keys {
        let _ = write!(s, ",{}", cell(k));
    }
    s.push_str(
        ",recovery,missions,home,success_pct,wilson_low_pct,wilson_high_pct,design_effect,\
         collisions,detected,detected_pct,delay_median_s,false_alarms,false_alarm_pct\n",
    );
    for r in rows {
        let _ = write!(s, "{}", r.point);
        for v in &r.values {
            let _ = write!(s, ",{}", cell(v));
        }
        let _ = writeln!(
            s,
            ",{},{},{},{:.2},{:.2},{:.2},{:.3},{},{},{:.2},{},{},{:.2}",
            r.recovery,
            r.missions,
            r.home,
            r.success_pct,
            r.wilson_pct.0,
            r.wilson_pct.1,
            r.design_effect,
            r.collisions,
            r.detected,
            r.detected_pct,
            opt(r.delay_median_s, 4),
            r.false_alarms,
            r.false_alarm_pct
        );
    }
    s
}

/// The sweep's table in Markdown.
pub fn markdown(keys: &[String], rows: &[SweepRow]) -> String {
    let mut s = String::from("| point |");
    let mut rule = String::from("|---:|");
    for k in keys {
        let _ = write!(s, " {k} |");
        rule.push_str("---:|");
    }
    s.push_str(
        " recovery | missions | success | 95 % Wilson | collisions | detected | delay median s | false alarms |\n",
    );
    rule.push_str("---|---:|---:|---:|---:|---:|---:|---:|\n");
    s.push_str(&rule);
    for r in rows {
        let _ = write!(s, "| {} |", r.point);
        for v in &r.values {
            let _ = write!(s, " {} |", v.replace('|', "\\|"));
        }
        let _ = writeln!(
            s,
            " {} | {} | {:.1}% | {:.1}-{:.1}% | {} | {:.1}% | {} | {} ({:.1}%) |",
            if r.recovery { "on" } else { "off" },
            r.missions,
            r.success_pct,
            r.wilson_pct.0,
            r.wilson_pct.1,
            r.collisions,
            r.detected_pct,
            r.delay_median_s
                .map(|d| format!("{d:.2}"))
                .unwrap_or_else(|| "-".into()),
            r.false_alarms,
            r.false_alarm_pct
        );
    }
    s
}

/// The x of each point: the value of a single numeric axis (log-scaled when it spans a decade
/// or more, all positive), else the point's index. Returns (x per point, axis label, log floor).
fn x_axis(keys: &[String], points: &[Vec<String>]) -> (Vec<f64>, String, Option<f64>) {
    let numeric: Option<Vec<f64>> = (keys.len() == 1)
        .then(|| {
            points
                .iter()
                .map(|v| toml::from_str::<toml::Table>(&format!("v = {}", v[0])).ok())
                .map(|t| match t.as_ref().and_then(|t| t.get("v")) {
                    Some(toml::Value::Float(f)) => Some(*f),
                    Some(toml::Value::Integer(i)) => Some(*i as f64),
                    _ => None,
                })
                .collect()
        })
        .flatten();
    match numeric {
        Some(xs) if xs.iter().all(|x| x.is_finite()) => {
            let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let log = (lo > 0.0 && hi / lo >= 10.0).then_some(lo);
            (xs, keys[0].clone(), log)
        }
        _ => (
            (0..points.len()).map(|i| i as f64).collect(),
            "grid point (sweep.csv lists its settings)".into(),
            None,
        ),
    }
}

/// The sweep's figure: success rate (with its Wilson interval) and false alarms per point, in
/// percent of the missions, recovery on (off dashed, when flown). `points` holds each point's
/// values.
pub fn chart(keys: &[String], points: &[Vec<String>], rows: &[SweepRow]) -> LineChart {
    let (xs, x_label, x_log_floor) = x_axis(keys, points);
    let mut series = Vec::new();
    for recovery in [true, false] {
        let rs: Vec<&SweepRow> = rows.iter().filter(|r| r.recovery == recovery).collect();
        if rs.is_empty() {
            continue;
        }
        let tag = if recovery { "" } else { ", recovery off" };
        let pts = |f: &dyn Fn(&SweepRow) -> f64| -> Vec<(f64, f64)> {
            let mut v: Vec<(f64, f64)> = rs.iter().map(|r| (xs[r.point], f(r))).collect();
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v
        };
        let line = if recovery {
            Stroke::SolidWithDots
        } else {
            Stroke::Dashed
        };
        series.push(Series {
            label: format!("success{tag}"),
            color: colors::BLUE,
            stroke: line,
            points: pts(&|r| r.success_pct),
        });
        if recovery {
            series.push(Series {
                label: "success, 95 % Wilson interval".into(),
                color: colors::CYAN,
                stroke: Stroke::Dots,
                points: pts(&|r| r.wilson_pct.0),
            });
            series.push(Series {
                label: String::new(),
                color: colors::CYAN,
                stroke: Stroke::Dots,
                points: pts(&|r| r.wilson_pct.1),
            });
        }
        series.push(Series {
            label: format!("false alarms{tag}"),
            color: colors::RED,
            stroke: line,
            points: pts(&|r| r.false_alarm_pct),
        });
    }
    LineChart {
        title: format!("Sweep over {}", keys.join(", ")),
        x_label,
        y_label: "missions (%)".into(),
        series,
        vlines: Vec::new(),
        x_range: None,
        y_range: Some((0.0, 100.0)),
        x_decimals: if x_log_floor.is_some() { 3 } else { 1 },
        y_decimals: 0,
        x_log_floor,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_split_outside_brackets_and_quotes() {
        assert_eq!(split_values("1, 2.5,3e-2"), ["1", "2.5", "3e-2"]);
        assert_eq!(split_values("[1,2],\"a,b\""), ["[1,2]", "\"a,b\""]);
    }

    #[test]
    fn grid_is_the_cartesian_product_read_by_the_settings_parser() {
        let axes = [
            parse_set("inflation_sigma=2,3").unwrap(),
            parse_set("recovery_nav.rss_gate_sd=3.5,4,5").unwrap(),
        ];
        let g = grid(&toml::Table::new(), &axes).unwrap();
        assert_eq!(g.len(), 6);
        assert_eq!(g[4].values, ["3", "4"]);
        assert_eq!(g[4].companion.inflation_sigma, 3.0);
        let file =
            config::parse("inflation_sigma = 3\n[recovery_nav]\nrss_gate_sd = 4.0\n").unwrap();
        assert_eq!(
            format!("{:?}", g[4].companion),
            format!("{file:?}"),
            "{}",
            g[4].toml
        );
    }

    #[test]
    fn bad_keys_and_values_name_the_flag_and_the_key() {
        let e = grid(&toml::Table::new(), &[parse_set("monitor.rate=1").unwrap()]).unwrap_err();
        let t = e.to_string();
        assert!(
            t.starts_with("--set monitor.rate=1: ") && t.contains("monitor"),
            "{t}"
        );
        let e = grid(
            &toml::Table::new(),
            &[parse_set("recovery_nav.rss_gate_sd=4,-1").unwrap()],
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "--set recovery_nav.rss_gate_sd=-1: recovery_nav.rss_gate_sd: must be a finite number > 0, got -1"
        );
        assert!(matches!(
            parse_set("recovery=true,false"),
            Err(SweepError::Recovery)
        ));
        assert!(matches!(
            parse_set("odometry_hz"),
            Err(SweepError::Syntax { .. })
        ));
        let e = parse_set("odometry_hz=fast").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--set odometry_hz=fast: not a TOML value"),
            "{e}"
        );
    }
}
