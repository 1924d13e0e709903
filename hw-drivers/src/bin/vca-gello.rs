//! `vca-gello`: calibrate and read a GELLO-style master arm (Dynamixel protocol 2.0).
//!
//! ```text
//! vca-gello calibrate --port /dev/ttyUSB0 --ids 1,2,3,4,5,6 --signs 1,1,-1,1,1,1 \
//!     --pose 0,-1.5708,1.5708,-1.5708,-1.5708,0 --gripper-id 7 \
//!     --gripper-open-raw 2300 --gripper-closed-raw 1700 --out gello_left.toml
//! vca-gello read --calibration gello_left.toml --seconds 10
//! vca-gello sim --servos 8          # a simulated chain on a pty, to try the two above
//! ```

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use vca_hw_drivers::dynamixel::control_table::{self as ct, ticks_to_rad};
use vca_hw_drivers::dynamixel::gello::wire_time;
use vca_hw_drivers::dynamixel::{
    Bus, GelloArm, GelloCalibration, GripperCalibration, SerialPort, find_offsets,
};
#[cfg(feature = "sim")]
use vca_hw_drivers::dynamixel::{PtyChain, SimChain, SimServo};

/// Calibrates and reads GELLO-style master arms (Dynamixel XL330 servos, protocol 2.0).
#[derive(Debug, Parser)]
#[command(name = "vca-gello", version)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Finds each joint's offset (a multiple of pi/2, as GELLO does) with the arm held in a
    /// known pose, and writes the calibration file.
    Calibrate {
        /// Serial port of the arm (a U2D2 or similar USB adapter).
        #[arg(long)]
        port: PathBuf,
        /// Baud rate, bit/s (the servos' Baud Rate register must match).
        #[arg(long, default_value_t = 1_000_000)]
        baud: u32,
        /// Servo ids of the joints, in the robot's joint order (comma-separated).
        #[arg(long, value_delimiter = ',', required = true)]
        ids: Vec<u8>,
        /// +1 or -1 per joint: whether the servo turns with the robot's joint or against it.
        #[arg(
            long,
            value_delimiter = ',',
            allow_hyphen_values = true,
            required = true
        )]
        signs: Vec<f64>,
        /// The robot's joint angles (rad) of the pose the arm is held in.
        #[arg(
            long,
            value_delimiter = ',',
            allow_hyphen_values = true,
            required = true
        )]
        pose: Vec<f64>,
        /// The robot's joint names (comma-separated, optional; checked against the count).
        #[arg(long, value_delimiter = ',')]
        joint_names: Vec<String>,
        /// Servo id of the gripper trigger, if any.
        #[arg(long)]
        gripper_id: Option<u8>,
        /// Trigger position (ticks) when released: opening 1.
        #[arg(long, requires = "gripper_id")]
        gripper_open_raw: Option<i32>,
        /// Trigger position (ticks) when pulled: opening 0.
        #[arg(long, requires = "gripper_id")]
        gripper_closed_raw: Option<i32>,
        /// The calibration file to write (TOML).
        #[arg(long)]
        out: PathBuf,
    },
    /// Reads the arm through its calibration: prints joint targets and the gripper opening,
    /// then the achieved loop rate (`gello_loop_rate_hz`) and the wire-time bound.
    Read {
        /// The calibration file.
        #[arg(long)]
        calibration: PathBuf,
        /// How long to read, seconds.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// How often to print a reading, Hz (0: never).
        #[arg(long, default_value_t = 5.0)]
        print_hz: f64,
    },
    /// Serves a simulated chain of XL330 servos (ids 1..=N) on a pseudo-terminal until
    /// Ctrl-C; prints the tty to pass as --port (builds with the `sim` feature).
    #[cfg(feature = "sim")]
    Sim {
        /// Number of servos.
        #[arg(long, default_value_t = 8)]
        servos: u8,
    },
}

fn main() -> anyhow::Result<()> {
    vca_bus::logging::init();
    match Args::parse().command {
        Command::Calibrate {
            port,
            baud,
            ids,
            signs,
            pose,
            joint_names,
            gripper_id,
            gripper_open_raw,
            gripper_closed_raw,
            out,
        } => {
            if signs.len() != ids.len() || pose.len() != ids.len() {
                bail!(
                    "{} ids, {} signs and {} pose angles: give one of each per joint",
                    ids.len(),
                    signs.len(),
                    pose.len()
                );
            }
            let mut bus = Bus::new(SerialPort::open(&port, baud)?);
            for &id in &ids {
                let info = bus
                    .ping(id)
                    .with_context(|| format!("pinging servo {id}"))?;
                tracing::info!(
                    id,
                    model = info.model_number,
                    firmware = info.firmware,
                    "servo"
                );
            }
            let mut raw = vec![0i32; ids.len()];
            bus.sync_read_i32(ct::PRESENT_POSITION, &ids, &mut raw)?;
            let servo_rad: Vec<f64> = raw.iter().map(|&t| ticks_to_rad(t)).collect();
            let (offsets, residual) = find_offsets(&servo_rad, &signs, &pose);
            for (i, (o, r)) in offsets.iter().zip(&residual).enumerate() {
                println!(
                    "joint {i} (servo {}): offset {:+.4} rad ({:+} x pi/2), residual {:.3} rad",
                    ids[i],
                    o,
                    (o / std::f64::consts::FRAC_PI_2).round(),
                    r
                );
            }
            let gripper = match (gripper_id, gripper_open_raw, gripper_closed_raw) {
                (Some(id), Some(open_raw), Some(closed_raw)) => Some(GripperCalibration {
                    id,
                    open_raw,
                    closed_raw,
                }),
                (Some(id), _, _) => {
                    let now = bus.read_i32(id, ct::PRESENT_POSITION)?;
                    bail!(
                        "gripper {id}: give --gripper-open-raw and --gripper-closed-raw (it reads {now} now)"
                    );
                }
                _ => None,
            };
            let cal = GelloCalibration {
                port,
                baud,
                joint_ids: ids,
                joint_names,
                signs,
                offsets_rad: offsets,
                gripper,
            };
            cal.save(&out)?;
            println!("wrote {}", out.display());
            if residual.iter().any(|&r| r > 0.5) {
                tracing::warn!("a residual above 0.5 rad: was the arm in the pose?");
            }
        }
        Command::Read {
            calibration,
            seconds,
            print_hz,
        } => {
            let cal = GelloCalibration::load(&calibration)?;
            let (baud, servos) = (cal.baud, cal.servo_ids().len());
            let arm = GelloArm::open(cal)?;
            let t0 = Instant::now();
            let print_every = (print_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / print_hz));
            while t0.elapsed().as_secs_f64() < seconds {
                std::thread::sleep(print_every.unwrap_or(Duration::from_millis(100)));
                if print_every.is_some() {
                    if let Some(s) = arm.latest() {
                        let joints: Vec<String> =
                            s.joints.iter().map(|q| format!("{q:+.3}")).collect();
                        println!(
                            "seq {} t {} joints [{}] gripper {:.2}",
                            s.seq,
                            s.stamp_ns,
                            joints.join(", "),
                            s.gripper
                        );
                    }
                }
            }
            let stats = arm.stats();
            println!("gello_loop_rate_hz {:.1} Hz", stats.rate_hz());
            println!("gello_cycle_errors {} count", stats.errors);
            let bound = wire_time(servos, baud, Duration::ZERO);
            println!(
                "gello_wire_time_ms {:.2} ms (one sync read of {servos} servos at {baud} baud, zero return delay: at most {:.0} Hz on a real bus)",
                bound.as_secs_f64() * 1e3,
                1.0 / bound.as_secs_f64()
            );
            if let Some(e) = arm.last_error() {
                tracing::warn!(error = %e, "last failed cycle");
            }
        }
        #[cfg(feature = "sim")]
        Command::Sim { servos } => {
            let chain = SimChain::new(
                (1..=servos)
                    .map(|id| SimServo::new(id, ct::MODEL_XL330_M288))
                    .collect(),
            );
            let pty = PtyChain::spawn(chain)?;
            println!("{}", pty.path().display());
            tracing::info!(tty = %pty.path().display(), servos, "simulated chain; Ctrl-C to stop");
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            rt.block_on(tokio::signal::ctrl_c())?;
        }
    }
    Ok(())
}
