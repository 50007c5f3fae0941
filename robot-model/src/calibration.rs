//! Sensor offsets measured at start-up by `stack calibrate` (docs/robot.md): the gyro's and
//! accelerometer's offsets averaged while the robot stands still before servo-on, and, measured
//! with the feet free (the robot hanging), the ankle force/torque sensors' offsets. The HAL
//! subtracts them from every reading of a run whose scenario names the file (`[iob]
//! calibration`).

use std::path::Path;

use serde::{Deserialize, Serialize};

/// The offsets of one calibration; each is subtracted from its sensor's reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The iob library the offsets were measured through.
    pub library: String,
    /// When (UTC, RFC 3339).
    pub measured_at: String,
    /// Length of the averaging [s].
    pub duration_s: f64,
    /// Gyro offset, IMU frame [rad/s].
    pub gyro_offset: [f64; 3],
    /// Accelerometer offset, IMU frame [m/s^2]: the mean reading less gravity's with the waist
    /// taken as level (as hrpsys's RobotHardware does).
    pub accel_offset: [f64; 3],
    /// Force/torque sensor offsets `[left, right]`, each `[fx, fy, fz, tx, ty, tz]` [N, N m], when
    /// they were measured (`stack calibrate --force-sensors`, feet free).
    pub force_offset: Option<[[f64; 6]; 2]>,
}

impl Calibration {
    /// Reads a calibration file; the message names the key where a value is not finite.
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
        let c: Self = toml::from_str(&text).map_err(|e| e.to_string())?;
        let finite = |key: &str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(format!("key `{key}`: not a finite number"))
            }
        };
        finite("gyro_offset", &c.gyro_offset)?;
        finite("accel_offset", &c.accel_offset)?;
        if let Some(f) = &c.force_offset {
            finite("force_offset", f.as_flattened())?;
        }
        Ok(c)
    }

    /// The file's text.
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).unwrap_or_default();
        format!("# Sensor offsets written by `stack calibrate` (docs/robot.md); subtracted from each reading.\n{body}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_calibration_reads_back_as_written_and_a_bad_value_names_its_key() {
        let c = Calibration {
            library: "/opt/robot/libiob.so".into(),
            measured_at: "2026-12-15T14:00:00Z".into(),
            duration_s: 10.0,
            gyro_offset: [0.01, -0.02, 0.005],
            accel_offset: [0.1, 0.0, -0.05],
            force_offset: Some([[1.0, 2.0, 3.0, 0.1, 0.2, 0.3], [-1.0, -2.0, -3.0, 0.0, 0.0, 0.0]]),
        };
        let dir = std::env::temp_dir().join(format!("calibration-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.toml");
        std::fs::write(&path, c.to_toml()).unwrap();
        assert_eq!(Calibration::from_file(&path).unwrap(), c);
        std::fs::write(&path, c.to_toml().replace("duration_s = 10.0", "duration_s = 10.0\nextra = 1")).unwrap();
        assert!(Calibration::from_file(&path).unwrap_err().contains("extra"));
        std::fs::write(&path, c.to_toml().replace("0.005", "nan")).unwrap();
        assert!(Calibration::from_file(&path).unwrap_err().contains("gyro_offset"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
