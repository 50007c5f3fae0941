//! `hal-hrp4`: the HAL process. Started by `stack run`; see the crate documentation. Two commands
//! of the robot path run here too, because the HAL owns the hardware: `hal-hrp4 iob-probe` and
//! `hal-hrp4 iob-calibrate` (what `stack iob-probe` and `stack calibrate` run).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use hal_hrp4::iob::{self, CalibrationOptions};
use hal_hrp4::process;
use robot_model::scenario::{Scenario, CONTROL_PERIOD_NS};

/// The robot path's commands of the HAL.
#[derive(Debug, Parser)]
#[command(name = "hal-hrp4")]
enum RobotCommand {
    /// Prints what an iob library has and supports, and its signal, without switching power or
    /// servos on (docs/robot.md).
    IobProbe {
        /// The vendor's iob shared library.
        library: PathBuf,
        /// Control periods of signals to wait for.
        #[arg(long, default_value_t = 40)]
        periods: u32,
        /// Size a library that its client sizes (hrpsys-base's reference library) with this many
        /// joints, 2 force sensors and one IMU before opening it, as the HAL does.
        #[arg(long)]
        joints: Option<usize>,
        /// Also write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Averages the IMU (and the force sensors with `--force-sensors`) with the robot still,
    /// before servo-on, and writes the offsets for a scenario's `[iob] calibration`.
    IobCalibrate {
        /// A scenario with `hal = "iob"` (its library, joint map and robot configuration).
        scenario: PathBuf,
        /// The calibration file to write.
        #[arg(long)]
        out: PathBuf,
        /// Averaging time [s] (hrpsys averages 10 s).
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Measure the force/torque sensors' offsets too: the feet must be free (robot hanging).
        #[arg(long)]
        force_sensors: bool,
    },
}

fn robot_command(command: RobotCommand) -> Result<(), String> {
    match command {
        RobotCommand::IobProbe { library, periods, joints, json } => {
            let report = iob::probe(&library, CONTROL_PERIOD_NS, periods.max(1), joints).map_err(|e| e.to_string())?;
            let text = serde_json::to_string_pretty(&report).unwrap_or_default();
            println!("{text}");
            if let Some(path) = json {
                std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
            }
            Ok(())
        }
        RobotCommand::IobCalibrate { scenario, out, duration, force_sensors } => {
            if !(0.1..=120.0).contains(&duration) {
                return Err(format!("--duration {duration}: allowed 0.1 to 120 s"));
            }
            let mut scenario = Scenario::from_file(&scenario).map_err(|e| e.to_string())?;
            // The file being written is not read.
            if let Some(iob) = scenario.iob.as_mut() {
                iob.calibration = None;
            }
            let robot = scenario.robot_config().map_err(|e| e.to_string())?;
            let model = robot.load_model().map_err(|e| e.to_string())?;
            let setup = scenario
                .iob_setup(&robot, &model)
                .map_err(|e| e.to_string())?
                .ok_or_else(|| format!("{}: not a robot scenario (hal = \"iob\")", scenario.source.display()))?;
            let calibration = iob::calibrate(&CalibrationOptions {
                library: setup.library,
                joints: setup.joint_of_iob.len(),
                force_sensors: robot.iob.force_sensors,
                imu: robot.iob.imu,
                period_ns: CONTROL_PERIOD_NS,
                signal_success: setup.iob.signal_success,
                duration_s: duration,
                force_sensors_free: force_sensors,
            })
            .map_err(|e| e.to_string())?;
            std::fs::write(&out, calibration.to_toml()).map_err(|e| format!("{}: {e}", out.display()))?;
            eprintln!(
                "calibrated over {:.1} s: gyro offset {:?} rad/s, accelerometer offset {:?} m/s^2{}; written to {}",
                calibration.duration_s,
                calibration.gyro_offset,
                calibration.accel_offset,
                if calibration.force_offset.is_some() { ", force sensor offsets" } else { "" },
                out.display()
            );
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    if std::env::args().nth(1).is_some_and(|a| a.starts_with("iob-")) {
        return match robot_command(RobotCommand::parse()) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        };
    }
    rt_support::child_process::child_main(
        "hal-hrp4",
        "The HAL process of the HRP-4 stack",
        shm_types::services::release_domain,
        |args| process::run(&args).map(|_| ()),
    )
}
