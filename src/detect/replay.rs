//! The GPS monitor replayed over a truth CSV ([`super::log::TruthCsv`]), row by row: the
//! monitor ([`GpsMonitor`]) sees plain values, the autopilot's attitude from the log or, without
//! it, the gyro's own.

use nalgebra::{UnitQuaternion, Vector3};

use super::log::{LogError, TruthCsv, TruthRow};
use super::monitor::{GpsMonitor, MonitorParams};
use super::Alarm;
use crate::localize::nav::{GpsFix, ImuInput, NavInit, NavParams, GRAVITY_M_S2};
use crate::localize::Gbs;

/// Attitude from the gyro, levelled by the accelerometer at start and corrected by a Mahony term
/// against the GPS-derived acceleration while GPS is trusted, used when the log carries no
/// `est_roll_rad,est_pitch_rad,est_yaw_rad` columns. Heading starts at zero: the
/// `initial_yaw_rad` of the default scenarios. On a 10 Hz log (one IMU sample per row) this is
/// too coarse: the IMU-based tests then false-alarm during take-off; log at 50 Hz or more.
struct GyroAttitude {
    q: UnitQuaternion<f64>,
    init: bool,
}

impl GyroAttitude {
    fn update(
        &mut self,
        accel_b: &Vector3<f64>,
        gyro_b: &Vector3<f64>,
        acc_ref_ned: &Vector3<f64>,
        dt: f64,
    ) {
        if !self.init {
            let f = accel_b;
            let roll = (-f.y).atan2(-f.z);
            let pitch = f.x.atan2((f.y * f.y + f.z * f.z).sqrt());
            self.q = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
            self.init = true;
            return;
        }
        let f_exp = self.q.inverse() * (acc_ref_ned - Vector3::new(0.0, 0.0, GRAVITY_M_S2));
        let corr = if accel_b.norm() > 1.0 {
            accel_b.normalize().cross(&f_exp.normalize()) * 0.5
        } else {
            Vector3::zeros()
        };
        self.q *= UnitQuaternion::from_scaled_axis((gyro_b + corr) * dt);
    }
}

/// The velocity-step test's error of one IMU sample of a truth CSV, m/s^2: the columns are the
/// mean specific force over the row's interval.
pub const CSV_MEAN_SAMPLE_SIGMA_M_S2: f64 = 0.1;

/// The monitor over the rows of one truth CSV: started on the first new fix after the first
/// row, then fed each row's IMU sample, baro, RSS readings and new fix.
pub struct CsvReplay {
    params: MonitorParams,
    nav_params: NavParams,
    gbs: Vec<Gbs>,
    monitor: Option<GpsMonitor>,
    att: GyroAttitude,
    prev_t: Option<f64>,
    prev_gps: Option<Vector3<f64>>,
    prev_gps_vel: Option<(f64, Vector3<f64>)>,
    acc_ref: Vector3<f64>,
    last_baro: f64,
    prev_t_init: bool,
    prev_fix_t: Option<f64>,
}

impl CsvReplay {
    /// A replay of `csv` with the filter's `nav_params` and the GBSs of its RSS columns.
    pub fn new(csv: &TruthCsv<'_>, nav_params: NavParams, gbs: Vec<Gbs>) -> Self {
        // Without the autopilot's attitude the tilt error of our own gyro integration reaches
        // degrees, far beyond the velocity-step test's model (g times it is the reference error
        // it allows for): that test is off then.
        let mut params = MonitorParams::default();
        params.enabled.velocity_step = csv.has_attitude();
        // The IMU columns are means over each row's interval, not held point samples: what one
        // of them misses of the specific force is far less than a point sample's vibration and
        // manoeuvre content. At 0.1 m/s^2 a 10 Hz log of the shipped 0.5 m/s drift raises the
        // live alarm in the same row, and 12 fault-free flights of the four fault-free
        // scenarios none (at the default 0.3 the drift goes unseen).
        params.velocity_step.accel_sample_sigma_m_s2 = CSV_MEAN_SAMPLE_SIGMA_M_S2;
        Self {
            params,
            nav_params,
            gbs,
            monitor: None,
            att: GyroAttitude {
                q: UnitQuaternion::identity(),
                init: false,
            },
            prev_t: None,
            prev_gps: None,
            prev_gps_vel: None,
            acc_ref: Vector3::zeros(),
            last_baro: f64::NAN,
            prev_t_init: false,
            prev_fix_t: None,
        }
    }

    /// Feeds one row and returns the alarms it raised.
    ///
    /// # Errors
    /// A field of the row that is missing or not a number, or time going backwards.
    pub fn row(&mut self, row: &TruthRow<'_>) -> Result<Vec<Alarm>, LogError> {
        let t = row.t_s()?;
        let dt = self.prev_t.map(|p| t - p).unwrap_or(0.0);
        if dt < 0.0 {
            return Err(row.time_backwards(t, dt));
        }
        self.prev_t = Some(t);
        let accel = row.vec3("imu_ax_m_s2", "imu_ay_m_s2", "imu_az_m_s2")?;
        let gyro = row.vec3("imu_p_rad_s", "imu_q_rad_s", "imu_r_rad_s")?;
        let gps = row.vec3("gps_north_m", "gps_east_m", "gps_down_m")?;
        let gps_valid = row.num("gps_valid")?.unwrap_or(0.0) > 0.5;
        let (Some(accel), Some(gyro)) = (accel, gyro) else {
            return Ok(Vec::new());
        };
        // The autopilot's attitude estimate when the log has it (MAVLink ATTITUDE), else our own.
        let q_prev = self.att.q;
        match row.attitude() {
            Some(q) => self.att.q = q,
            None => self.att.update(&accel, &gyro, &self.acc_ref, dt),
        }
        // The IMU columns are means over the row's interval: rotated by the attitude halfway
        // through it.
        // (With the end attitude instead, 4 of the 12 fault-free flights above false-alarm.)
        let q_mid = if self.prev_t_init {
            q_prev.slerp(&self.att.q, 0.5)
        } else {
            self.att.q
        };
        self.prev_t_init = true;
        // Without `gps_t_s`, a new fix is a row whose GPS values differ from the previous row's
        // (the log repeats the last fix between fixes); a frozen fix then shows as "no new fix"
        // and is caught by the dropout timeout.
        // With the fixes' arrival times (`gps_t_s`) a new fix is a new time, so a frozen fix
        // is a fix (the freeze test sees it, as live).
        let fix_t = row.gps_fix_t_s();
        let new_fix = match (gps, gps_valid, fix_t) {
            (Some(_), true, Some(ft)) => self.prev_fix_t != Some(ft),
            (Some(p), true, None) => self.prev_gps != Some(p),
            _ => false,
        };
        if new_fix {
            self.prev_fix_t = fix_t;
        }
        let Some(m) = self.monitor.as_mut() else {
            if let (true, Some(p)) = (new_fix && dt > 0.0, gps) {
                let init = NavInit {
                    t_s: t,
                    pos_ned_m: p,
                    pos_sigma_m: 3.0,
                    vel_ned_m_s: Vector3::zeros(),
                    vel_sigma_m_s: 1.0,
                };
                self.monitor = Some(GpsMonitor::new(
                    self.params,
                    self.nav_params.clone(),
                    self.gbs.clone(),
                    init,
                ));
                self.prev_gps = Some(p);
            }
            return Ok(Vec::new());
        };
        let mut alarms = m.on_imu(ImuInput {
            t_s: t,
            dt_s: dt,
            accel_b_m_s2: accel,
            gyro_b_rad_s: gyro,
            q_nb: q_mid,
        });
        if let Some(b) = row.num("baro_alt_m")? {
            if b != self.last_baro {
                self.last_baro = b;
                m.on_baro(t, b);
            }
        }
        let readings = row.rss();
        if !readings.is_empty() {
            m.on_rss(t, readings);
        }
        if new_fix {
            if let Some(p) = gps {
                let vel = row.gps_vel_ned_m_s();
                if let (Some(v), Some((tp, vp))) = (vel, self.prev_gps_vel) {
                    if t - tp > 1e-3 && m.gps_trusted() {
                        let a = (v - vp) / (t - tp);
                        self.acc_ref += (a - self.acc_ref) * 0.3;
                    }
                }
                if let Some(v) = vel {
                    self.prev_gps_vel = Some((t, v));
                }
                // At its arrival time when the log has it (within the row's interval).
                let t_fix = fix_t.filter(|ft| *ft <= t && t - *ft < 0.05).unwrap_or(t);
                alarms.extend(m.on_gps(GpsFix {
                    t_s: t_fix,
                    pos_ned_m: p,
                    vel_ned_m_s: vel,
                }));
                self.prev_gps = Some(p);
            }
        }
        Ok(alarms)
    }
}
