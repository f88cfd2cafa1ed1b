//! The event log: every transition of the companion as one [`Event`] and as a STATUSTEXT with
//! the prefix [`STATUS_PREFIX`].

use mavlink::dialects::common as c;
use rcaapf_mav::codec;

use super::{Companion, Phase, STATUS_PREFIX};
use crate::detect::Alarm;

/// One line of the event log.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Event {
    /// Vehicle time (s).
    pub t_s: f64,
    pub event: &'static str,
    pub phase: Phase,
    #[serde(flatten)]
    pub detail: serde_json::Map<String, serde_json::Value>,
}

fn detail(pairs: &[(&str, serde_json::Value)]) -> serde_json::Map<String, serde_json::Value> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

impl Companion {
    pub(super) fn emit(&mut self, event: &'static str, pairs: &[(&str, serde_json::Value)]) {
        let d = detail(pairs);
        let mut text = format!("{STATUS_PREFIX} {event}");
        for (k, v) in &d {
            let s = match v {
                serde_json::Value::Number(n) => n
                    .as_f64()
                    .map(|x| format!("{x:.2}"))
                    .unwrap_or_else(|| n.to_string()),
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            text.push_str(&format!(" {k}={s}"));
        }
        let sev = if matches!(event, "fault_detected" | "failed") {
            c::MavSeverity::MAV_SEVERITY_CRITICAL
        } else {
            c::MavSeverity::MAV_SEVERITY_NOTICE
        };
        let chunk_id = (self.events.len() as u16).wrapping_add(1).max(1);
        for msg in codec::statustext(sev, &text, chunk_id) {
            self.out.send(msg);
        }
        self.events.push(Event {
            t_s: self.time_s(),
            event,
            phase: self.phase,
            detail: d,
        });
    }

    /// An alarm's fields for the event log and STATUSTEXT.
    pub(super) fn alarm_fields(a: &Alarm) -> [(&'static str, serde_json::Value); 4] {
        [
            ("kind", a.kind.name().into()),
            ("onset_s", a.t_onset_est_s.into()),
            ("detect_s", a.t_detect_s.into()),
            ("statistic", a.statistic.into()),
        ]
    }
}
