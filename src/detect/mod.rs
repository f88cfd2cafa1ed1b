//! GPS fault detection (the first stage of RCA-APF): statistical tests on the residuals between
//! each GPS fix and the IMU-propagated prediction of the navigation filter
//! ([`crate::localize::nav`]), plus two tests that do not need the filter's trust in GPS.
//!
//! | test | catches | statistic |
//! | --- | --- | --- |
//! | [`gate::ChiSquareGate`] | jumps (offsets, garbage) | NIS `nu^T S^-1 nu` against a chi-square quantile |
//! | [`cusum::Cusum`] (Page 1954) | mean shifts, drags, noise increase | CUSUM of the whitened innovation, with change-point estimate |
//! | [`freeze::FreezeTest`] | a frozen fix while the IMU says the vehicle moves | repeated fix vs IMU displacement, and a windowed displacement test |
//! | [`rss_consistency::RssConsistency`] | slow drags that stay inside the innovation gate | CUSUM of the GPS-vs-RSS-fix NIS |
//! | [`dropout::DropoutTimeout`] | no fix | time since the last fix |
//! | [`velocity_step::VelocityStep`] | a consistent drag (the GPS velocity steps, the IMU felt nothing) | Wald test of a step in GPS velocity minus IMU-integrated velocity, quadratic trend removed |
//! | the same on the companion's INS ([`monitor::ins_reference_accel`]) | slower consistent drags, in calm air | the same test, the specific force rotated by the strapdown attitude, bias removed, over a longer window |
//! | [`gps_free_fork::GpsFreeForks`] | velocity ramps (the fix accelerates away; run by the companion) | NIS of the fix against copies of the companion's INS that stopped taking GPS 5-30 s ago |
//! | [`air_data::WindStep`] | a slow consistent drag (run by the companion, from its drag-aided filter) | CUSUM of the apparent wind, GPS velocity minus the accelerometer's drag airspeed |
//!
//! All are sans-IO structs: `update(...)` takes plain values and returns an [`Alarm`] when one
//! fires. [`monitor::GpsMonitor`] wires them to the filter, stops fusing GPS on the first alarm and
//! rewinds the filter to the last trusted state before the estimated onset.
//!
//! Around the monitor: [`log`] reads flight logs (a truth CSV, a MAVLink .tlog), [`replay`] runs
//! the monitor over a truth CSV row by row, and `flight` (feature `sim`) over a simulated flight.

pub mod air_data;
pub mod cusum;
pub mod dropout;
#[cfg(feature = "sim")]
pub mod flight;
pub mod freeze;
pub mod gate;
pub mod gps_free_fork;
pub mod log;
pub mod monitor;
pub mod replay;
pub mod rss_consistency;
pub mod stats;
pub mod velocity_step;

/// Which test fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum AlarmKind {
    /// Per-fix chi-square gate on the innovation.
    Gate,
    /// CUSUM of the whitened innovation.
    Cusum,
    /// Frozen fix while the IMU says the vehicle moves.
    Freeze,
    /// GPS inconsistent with the RSS position fix.
    RssInconsistent,
    /// No fix for longer than the timeout.
    Dropout,
    /// A step in the GPS velocity that the IMU did not feel.
    VelocityStep,
    /// A step in the apparent wind (GPS velocity minus the drag-read airspeed).
    WindStep,
    /// The fix against a GPS-free fork of the companion's INS.
    GpsFreeFork,
}

impl AlarmKind {
    /// Name used in JSON output and tables.
    pub fn name(self) -> &'static str {
        match self {
            AlarmKind::Gate => "gate",
            AlarmKind::Cusum => "cusum",
            AlarmKind::Freeze => "freeze",
            AlarmKind::RssInconsistent => "rss_inconsistent",
            AlarmKind::Dropout => "dropout",
            AlarmKind::VelocityStep => "velocity_step",
            AlarmKind::WindStep => "air_data",
            AlarmKind::GpsFreeFork => "gps_free_fork",
        }
    }
}

/// One alarm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alarm {
    /// Which test.
    pub kind: AlarmKind,
    /// When it fired, s.
    pub t_detect_s: f64,
    /// The test's estimate of the fault onset, s (CUSUM: Page's change point; freeze: the first
    /// repeated fix; dropout: the last fix plus one period; gate: the fix itself).
    pub t_onset_est_s: f64,
    /// The test statistic at detection (NIS, CUSUM sum, displacement in sigma, or seconds).
    pub statistic: f64,
    /// The threshold it crossed.
    pub threshold: f64,
}
