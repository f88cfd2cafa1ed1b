//! The event log: every transition of the companion as one [`Event`], stamped with the vehicle
//! time ([`TimedEvent`], one JSON line of `events.jsonl` and of `rcaapf companion`'s stdout), and
//! as a STATUSTEXT with the prefix [`STATUS_PREFIX`].

use mavlink::dialects::common as c;
use rcaapf_mav::codec;
use serde::{Deserialize, Serialize};

use super::{Companion, Phase, STATUS_PREFIX};
use crate::detect::Alarm;

/// One line of the event log: `{"t_s":..,"event":"<name>","phase":"<phase>",<fields>}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimedEvent {
    /// Vehicle time (s).
    pub t_s: f64,
    #[serde(flatten)]
    pub event: Event,
}

/// What happened, tagged `event` with its snake_case name. Each carries the phase the companion
/// is in once it happened, then its fields, written in their declaration order (alphabetical).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// The vehicle was heard: streams requested, parameters read, mission download begun.
    Connected {
        phase: Phase,
    },
    /// The mission's items.
    MissionDownloaded {
        phase: Phase,
        items: usize,
    },
    /// The geofence's items.
    FenceDownloaded {
        phase: Phase,
        items: usize,
    },
    /// The geofence holds more circles and polygon vertices than the planners take
    /// ([`MAX_OBSTACLE_POINTS`](rcaapf_mav::world::MAX_OBSTACLE_POINTS)): a recovery will find
    /// no plan around it.
    FenceTooLarge {
        phase: Phase,
        limit: usize,
        points: usize,
    },
    /// The monitor started, with this many GBS sites.
    Monitoring {
        phase: Phase,
        gbs: usize,
    },
    /// The autopilot reports GPS unhealthy while the companion's tests have not fired.
    Suspect {
        phase: Phase,
        reason: String,
    },
    /// A dropout alarm waits out its grace.
    GpsGap {
        phase: Phase,
        detect_s: f64,
    },
    /// The fix returned within the grace: the monitor restarts.
    GpsBack {
        phase: Phase,
    },
    /// The first alarm, acted on as a fault.
    FaultDetected {
        phase: Phase,
        #[serde(flatten)]
        alarm: AlarmFields,
    },
    /// A later alarm, reported only.
    Alarm {
        phase: Phase,
        #[serde(flatten)]
        alarm: AlarmFields,
    },
    /// Gusts learnt before the fault: what the air-data test measured (`sigma_m_s`) and what the
    /// recovery filter took (capped).
    Gusts {
        phase: Phase,
        applied_sigma_m_s: f64,
        sigma_m_s: f64,
    },
    /// The autopilot navigates on the companion's estimate, GPS off.
    SourceSwitched {
        phase: Phase,
        source: NavSource,
    },
    /// The vehicle holds position (AUTO.LOITER).
    Holding {
        phase: Phase,
    },
    /// A new plan: the position sigma it was planned for, the obstacles' inflation (vehicle
    /// radius included), its waypoints (NE, m) and the planner's wall time (reported only).
    Replan {
        phase: Phase,
        compute_ms: f64,
        inflation_m: f64,
        sigma_m: f64,
        waypoints: Vec<[f64; 2]>,
    },
    /// The flown plan kept under the grown sigma, with the rest of it this clear.
    PlanKept {
        phase: Phase,
        clearance_m: f64,
        sigma_m: f64,
    },
    /// No plan reaches the goal (repeated at most every 5 s).
    NoPath {
        phase: Phase,
    },
    /// The plan uploaded as a mission of this many waypoints.
    UploadDone {
        phase: Phase,
        waypoints: usize,
    },
    UploadFailed {
        phase: Phase,
        reason: String,
    },
    /// MISSION_START acknowledged: the recovery is flown.
    MissionResumed {
        phase: Phase,
    },
    /// A recovery mission item reached.
    ItemReached {
        phase: Phase,
        seq: u16,
    },
    /// The first returning fix fused again after a dropout take-over, with its NIS.
    GpsReadmitted {
        phase: Phase,
        nis: f64,
    },
    /// The dead reckoning reset to returning fixes it kept rejecting, by this much.
    GpsReset {
        phase: Phase,
        jump_m: f64,
    },
    /// A restarted companion took over a recovery under way: its filter started from the
    /// vehicle's LOCAL_POSITION_NED (`position: vehicle`) or, the vehicle having no valid
    /// position, from an RSS fix (`position: rss`), with this horizontal sigma (m).
    Rejoined {
        phase: Phase,
        /// Since the companion's first vehicle timestamp (s).
        after_s: f64,
        position: String,
        sigma_m: f64,
        source: NavSource,
    },
    Landed {
        phase: Phase,
    },
    CommandFailed {
        phase: Phase,
        reason: String,
    },
    DownloadFailed {
        phase: Phase,
        reason: String,
    },
    /// The recovery gave up (a parameter write failed).
    Failed {
        phase: Phase,
        reason: String,
    },
    /// A vehicle timestamp off the clock's timeline (more than `clock_jump_max_s` ahead, or
    /// behind): not adopted (`adopted: false`), or adopted once the vehicle's stream kept to
    /// the new timeline (`adopted: true`). From the clock's time to the timestamp's (s).
    ClockJump {
        phase: Phase,
        adopted: bool,
        from_s: f64,
        to_s: f64,
    },
    /// The autopilot rebooted (its timestamps went back to a new boot and kept to it): the
    /// clock is re-based from `from_s` to the new boot's `to_s`, and the companion syncs again
    /// from scratch (announce, streams, mission and fence).
    VehicleRebooted {
        phase: Phase,
        from_s: f64,
        to_s: f64,
    },
    /// A previous instance's checkpoint not used at the rejoin, and why.
    CheckpointRefused {
        phase: Phase,
        reason: String,
    },
    /// A vehicle timestamp past any plausible boot time (`MAX_BOOT_US`): refused, the first
    /// of a run reported.
    BadClock {
        phase: Phase,
        stamp_s: f64,
    },
    /// The vehicle's frames come from a new address: synced again from scratch
    /// (`Companion::peer_changed`).
    PeerChanged {
        phase: Phase,
    },
}

/// An alarm's fields in [`Event::FaultDetected`] and [`Event::Alarm`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlarmFields {
    /// When the test fired (vehicle time, s).
    pub detect_s: f64,
    /// The test ([`crate::detect::AlarmKind::name`]).
    pub kind: String,
    /// The estimated onset of the fault (s).
    pub onset_s: f64,
    /// The test statistic when it fired.
    pub statistic: f64,
}

impl From<&Alarm> for AlarmFields {
    fn from(a: &Alarm) -> Self {
        Self {
            detect_s: a.t_detect_s,
            kind: a.kind.name().to_string(),
            onset_s: a.t_onset_est_s,
            statistic: a.statistic,
        }
    }
}

/// The navigation source the autopilot is switched to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NavSource {
    /// The companion's RSS/IMU estimate, as external vision (ODOMETRY).
    RssImu,
}

impl Event {
    /// The event's name, as tagged in the log.
    pub fn name(&self) -> &'static str {
        match self {
            Event::Connected { .. } => "connected",
            Event::MissionDownloaded { .. } => "mission_downloaded",
            Event::FenceDownloaded { .. } => "fence_downloaded",
            Event::FenceTooLarge { .. } => "fence_too_large",
            Event::Monitoring { .. } => "monitoring",
            Event::Suspect { .. } => "suspect",
            Event::GpsGap { .. } => "gps_gap",
            Event::GpsBack { .. } => "gps_back",
            Event::FaultDetected { .. } => "fault_detected",
            Event::Alarm { .. } => "alarm",
            Event::Gusts { .. } => "gusts",
            Event::SourceSwitched { .. } => "source_switched",
            Event::Holding { .. } => "holding",
            Event::Replan { .. } => "replan",
            Event::PlanKept { .. } => "plan_kept",
            Event::NoPath { .. } => "no_path",
            Event::UploadDone { .. } => "upload_done",
            Event::UploadFailed { .. } => "upload_failed",
            Event::MissionResumed { .. } => "mission_resumed",
            Event::ItemReached { .. } => "item_reached",
            Event::GpsReadmitted { .. } => "gps_readmitted",
            Event::GpsReset { .. } => "gps_reset",
            Event::Rejoined { .. } => "rejoined",
            Event::Landed { .. } => "landed",
            Event::CommandFailed { .. } => "command_failed",
            Event::DownloadFailed { .. } => "download_failed",
            Event::Failed { .. } => "failed",
            Event::ClockJump { .. } => "clock_jump",
            Event::VehicleRebooted { .. } => "vehicle_rebooted",
            Event::CheckpointRefused { .. } => "checkpoint_refused",
            Event::BadClock { .. } => "bad_clock",
            Event::PeerChanged { .. } => "peer_changed",
        }
    }

    /// The phase the companion is in once the event happened.
    pub fn phase(&self) -> Phase {
        match self {
            Event::Connected { phase }
            | Event::MissionDownloaded { phase, .. }
            | Event::FenceDownloaded { phase, .. }
            | Event::FenceTooLarge { phase, .. }
            | Event::Monitoring { phase, .. }
            | Event::Suspect { phase, .. }
            | Event::GpsGap { phase, .. }
            | Event::GpsBack { phase }
            | Event::FaultDetected { phase, .. }
            | Event::Alarm { phase, .. }
            | Event::Gusts { phase, .. }
            | Event::SourceSwitched { phase, .. }
            | Event::Holding { phase }
            | Event::Replan { phase, .. }
            | Event::PlanKept { phase, .. }
            | Event::NoPath { phase }
            | Event::UploadDone { phase, .. }
            | Event::UploadFailed { phase, .. }
            | Event::MissionResumed { phase }
            | Event::ItemReached { phase, .. }
            | Event::GpsReadmitted { phase, .. }
            | Event::GpsReset { phase, .. }
            | Event::Rejoined { phase, .. }
            | Event::Landed { phase }
            | Event::CommandFailed { phase, .. }
            | Event::DownloadFailed { phase, .. }
            | Event::Failed { phase, .. }
            | Event::ClockJump { phase, .. }
            | Event::VehicleRebooted { phase, .. }
            | Event::CheckpointRefused { phase, .. }
            | Event::BadClock { phase, .. }
            | Event::PeerChanged { phase } => *phase,
        }
    }

    /// The STATUSTEXT of the event: `RCAAPF: <name> key=value ...`, the fields in their log
    /// order, numbers to two decimals, strings bare, arrays as JSON.
    fn status_text(&self) -> String {
        let mut text = format!("{STATUS_PREFIX} {}", self.name());
        let fields = match serde_json::to_value(self) {
            Ok(serde_json::Value::Object(fields)) => fields,
            _ => serde_json::Map::new(),
        };
        for (k, v) in fields
            .iter()
            .filter(|(k, _)| !matches!(k.as_str(), "event" | "phase"))
        {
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
        text
    }
}

impl Companion {
    /// Logs `event` and sends it as STATUSTEXT (critical for a fault and a failure).
    pub(super) fn emit(&mut self, event: Event) {
        let sev = if matches!(event, Event::FaultDetected { .. } | Event::Failed { .. }) {
            c::MavSeverity::MAV_SEVERITY_CRITICAL
        } else {
            c::MavSeverity::MAV_SEVERITY_NOTICE
        };
        let chunk_id = (self.events.len() as u16).wrapping_add(1).max(1);
        for msg in codec::statustext(sev, &event.status_text(), chunk_id) {
            self.out.send(msg);
        }
        self.events.push(TimedEvent {
            t_s: self.time_s(),
            event,
        });
    }
}

#[cfg(test)]
mod tests;
