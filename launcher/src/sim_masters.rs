//! Simulated GELLO master arms for `vca collect` in simulation: one chain of XL330 servos per
//! robot arm (its joints, then the gripper trigger) served on a pseudo-terminal, answering with
//! the timing of a real bus at the configured baud rate, and moved along a scripted motion.
//!
//! The chains are `vca_hw_drivers::dynamixel::SimChain`s; what this module adds is the wire
//! time (a pty has none): every answer is written `(request bytes + answer bytes) x 10 bits /
//! baud` after its request arrived, so a sync read of 7 servos takes 1.3 ms at 1 Mbaud and
//! 22 ms at 57600 baud, as on the wire (zero Return Delay Time, as GELLO sets it). Before each
//! sync read the servos are put at the scripted pose of that instant ([`scripted_pose`]), so
//! what the master arm driver reads is the script sampled exactly at its read time.
//!
//! Each arm gets a calibration file (`gello_sim_<arm>.toml`: ids 1..=n joints, n+1 the
//! trigger, signs +1, offsets pi, trigger 1700..2300 ticks) naming its pty, for `[teleop]
//! masters`.

use std::f64::consts::PI;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use vca_hw_drivers::dynamixel::control_table::MODEL_XL330_M288;
use vca_hw_drivers::dynamixel::transport::{byte_time, make_raw};
use vca_hw_drivers::dynamixel::{
    Decoded, Decoder, GelloCalibration, GripperCalibration, Instruction, SimChain, SimServo,
};

/// Period of the scripted motion, ns.
pub(crate) const PERIOD_NS: u64 = 4_000_000_000;
/// Amplitude of the scripted motion of the first three joints of each arm, rad.
pub(crate) const AMPLITUDE_RAD: f64 = 0.15;
/// Trigger ticks at opening 0 and 1.
const CLOSED_RAW: i32 = 1700;
const OPEN_RAW: i32 = 2300;

/// What the simulated operator does with the master arms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Motion {
    /// Hold them at the robot's home pose.
    Still,
    /// The scripted motion of [`scripted_pose`].
    Sine,
}

/// The scripted pose of an arm at wall-clock time `t_ns` (ns since the Unix epoch), from its
/// home `home` (joints in rad, then the gripper opening in `[0, 1]`), written into `out` (same
/// length). With phase `p = 2 pi (t_ns mod PERIOD_NS) / PERIOD_NS`: joint `j < 3` is
/// `home[j] + AMPLITUDE_RAD sin(p + j)`, the other joints stay at home, the gripper opening is
/// `0.8 + 0.2 cos p`. Peak joint speed `AMPLITUDE_RAD 2 pi / 4 s = 0.24 rad/s`, well under the
/// robot's limits, so the commanded action follows it one-to-one.
pub(crate) fn scripted_pose(home: &[f64], t_ns: u64, out: &mut [f64]) {
    let p = 2.0 * PI * (t_ns % PERIOD_NS) as f64 / PERIOD_NS as f64;
    let n = home.len();
    for (j, (o, h)) in out.iter_mut().zip(home).enumerate() {
        *o = if j + 1 == n {
            0.8 + 0.2 * p.cos()
        } else if j < 3 {
            h + AMPLITUDE_RAD * (p + j as f64).sin()
        } else {
            *h
        };
    }
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

/// Joint angle (rad) to ticks under the calibration this module writes (offset pi, sign +1).
fn joint_ticks(q: f64) -> i32 {
    ((q + PI) * 4096.0 / (2.0 * PI)).round() as i32
}

fn gripper_ticks(g: f64) -> i32 {
    (f64::from(CLOSED_RAW) + g.clamp(0.0, 1.0) * f64::from(OPEN_RAW - CLOSED_RAW)).round() as i32
}

/// One simulated master arm on a pty, with wire timing (see the module documentation).
#[derive(Debug)]
struct TimedChain {
    path: PathBuf,
    stop: Arc<AtomicBool>,
    sync_reads: Arc<AtomicU64>,
    /// Wall-clock ns of the first sync read (0: none yet).
    first_read_ns: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
    _slave: OwnedFd,
}

/// What the serving thread needs.
struct Serve {
    master: std::fs::File,
    chain: SimChain,
    home: Vec<f64>,
    motion: Motion,
    baud: u32,
    stop: Arc<AtomicBool>,
    sync_reads: Arc<AtomicU64>,
    first_read_ns: Arc<AtomicU64>,
}

impl TimedChain {
    fn spawn(home: Vec<f64>, motion: Motion, baud: u32) -> Result<TimedChain> {
        let servos = u8::try_from(home.len()).context("too many joints")?;
        let chain = SimChain::new(
            (1..=servos)
                .map(|id| SimServo::new(id, MODEL_XL330_M288))
                .collect(),
        );
        let pty = nix::pty::openpty(None, None).context("opening a pseudo-terminal")?;
        make_raw(&pty.slave, nix::sys::termios::BaudRate::B1000000)
            .context("raw mode on the pseudo-terminal")?;
        let path = nix::unistd::ttyname(pty.slave.as_fd()).context("naming the pty")?;
        let stop = Arc::new(AtomicBool::new(false));
        let sync_reads = Arc::new(AtomicU64::new(0));
        let first_read_ns = Arc::new(AtomicU64::new(0));
        let serve = Serve {
            first_read_ns: first_read_ns.clone(),
            master: std::fs::File::from(pty.master),
            chain,
            home,
            motion,
            baud,
            stop: stop.clone(),
            sync_reads: sync_reads.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("sim-master".into())
            .spawn(move || serve.run())
            .context("starting the simulated master arm")?;
        Ok(TimedChain {
            path,
            stop,
            sync_reads,
            first_read_ns,
            thread: Some(thread),
            _slave: pty.slave,
        })
    }
}

impl Drop for TimedChain {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Serve {
    /// Puts every servo at the pose of now.
    fn pose_now(&mut self, pose: &mut [f64]) {
        match self.motion {
            Motion::Still => pose.copy_from_slice(&self.home),
            Motion::Sine => scripted_pose(&self.home, now_ns(), pose),
        }
        let n = pose.len();
        for (i, &q) in pose.iter().enumerate() {
            let ticks = if i + 1 == n {
                gripper_ticks(q)
            } else {
                joint_ticks(q)
            };
            self.chain.set_present_position(i as u8 + 1, ticks);
        }
    }

    fn run(mut self) {
        use std::io::{Read, Write};
        let mut decoder = Decoder::new();
        let mut buf = [0u8; 1024];
        let mut out = Vec::with_capacity(1024);
        let mut pose = vec![0.0; self.home.len()];
        let byte = byte_time(self.baud);
        while !self.stop.load(Ordering::Relaxed) {
            let ready = {
                let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLIN)];
                poll(&mut fds, PollTimeout::from(20u16)).unwrap_or(0)
            };
            if ready == 0 {
                continue;
            }
            let arrived = Instant::now();
            let n = match self.master.read(&mut buf) {
                Ok(n) => n,
                // EIO while no one has the slave open: wait for the next client.
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(5));
                    continue;
                }
            };
            decoder.push(&buf[..n]);
            while let Some(d) = decoder.next_packet() {
                let request_len = match &d {
                    Decoded::Packet(p) => {
                        if Instruction::from_code(p.instruction) == Some(Instruction::SyncRead) {
                            self.pose_now(&mut pose);
                            if self.sync_reads.fetch_add(1, Ordering::Relaxed) == 0 {
                                self.first_read_ns.store(now_ns(), Ordering::Relaxed);
                            }
                        }
                        p.encode().map_or(n, |b| b.len())
                    }
                    Decoded::BadCrc { .. } => n,
                };
                let answers = self.chain.handle(&d);
                out.clear();
                for a in answers {
                    // Status packets are short: always within the length field.
                    let _ = a.encode_into(&mut out);
                }
                let wire = Duration::from_secs_f64((request_len + out.len()) as f64 * byte);
                std::thread::sleep((arrived + wire).saturating_duration_since(Instant::now()));
                if !out.is_empty() {
                    let _ = self.master.write_all(&out);
                }
            }
        }
    }
}

/// The simulated master arms of a session, one per robot arm.
#[derive(Debug)]
pub(crate) struct SimMasters {
    chains: Vec<TimedChain>,
    calibrations: Vec<PathBuf>,
}

impl SimMasters {
    /// Starts one master arm per entry of `homes` (each arm's home: joints in rad, then the
    /// gripper opening) at `baud`, and writes their calibration files into `dir`.
    pub(crate) fn start(
        dir: &Path,
        homes: &[Vec<f64>],
        motion: Motion,
        baud: u32,
    ) -> Result<SimMasters> {
        let mut chains = Vec::new();
        let mut calibrations = Vec::new();
        for (arm, home) in homes.iter().enumerate() {
            let joints = home.len().saturating_sub(1);
            let chain = TimedChain::spawn(home.clone(), motion, baud)?;
            let cal = GelloCalibration {
                port: chain.path.clone(),
                baud,
                joint_ids: (1..=joints as u8).collect(),
                joint_names: Vec::new(),
                signs: vec![1.0; joints],
                offsets_rad: vec![PI; joints],
                gripper: Some(GripperCalibration {
                    id: joints as u8 + 1,
                    open_raw: OPEN_RAW,
                    closed_raw: CLOSED_RAW,
                }),
            };
            let path = dir.join(format!("gello_sim_{arm}.toml"));
            cal.save(&path)
                .with_context(|| format!("writing {}", path.display()))?;
            tracing::info!(arm, tty = %chain.path.display(), baud, ?motion, "simulated master arm");
            chains.push(chain);
            calibrations.push(path);
        }
        Ok(SimMasters {
            chains,
            calibrations,
        })
    }

    /// The calibration files, in arm order (for `[teleop] masters`).
    pub(crate) fn calibrations(&self) -> &[PathBuf] {
        &self.calibrations
    }

    /// Sync reads answered per second by each arm since its first one: the master arm
    /// driver's achieved loop rate (it runs one sync read per cycle).
    pub(crate) fn sync_read_rates_hz(&self) -> Vec<f64> {
        let now = now_ns();
        self.chains
            .iter()
            .map(|c| {
                let first = c.first_read_ns.load(Ordering::Relaxed);
                let s = now.saturating_sub(first) as f64 / 1e9;
                if first == 0 || s <= 0.0 {
                    0.0
                } else {
                    c.sync_reads.load(Ordering::Relaxed) as f64 / s
                }
            })
            .collect()
    }

    /// Sync reads answered so far, per arm.
    pub(crate) fn sync_reads(&self) -> Vec<u64> {
        self.chains
            .iter()
            .map(|c| c.sync_reads.load(Ordering::Relaxed))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vca_hw_drivers::dynamixel::{GelloArm, SerialPort};

    #[test]
    fn the_scripted_pose_starts_at_home_plus_the_phase_and_stays_in_range() {
        let home = [0.0, -2.0, 2.0, -1.5, -1.5, 1.5, 1.0];
        let mut q = [0.0; 7];
        scripted_pose(&home, 0, &mut q);
        assert_eq!(q[0], 0.0);
        assert!((q[1] - (-2.0 + AMPLITUDE_RAD * 1f64.sin())).abs() < 1e-12);
        assert_eq!(&q[3..6], &home[3..6]);
        assert!((q[6] - 1.0).abs() < 1e-12);
        for k in 0..100u64 {
            scripted_pose(&home, k * PERIOD_NS / 37, &mut q);
            assert!((0.6..=1.0).contains(&q[6]));
            for j in 0..6 {
                assert!((q[j] - home[j]).abs() <= AMPLITUDE_RAD + 1e-12);
            }
        }
    }

    #[test]
    fn the_gello_driver_reads_the_script_through_the_timed_chain() {
        let dir = tempfile::tempdir().unwrap();
        let home = vec![0.1, -1.5, 1.5, -1.0, -1.5, 0.5, 1.0];
        let masters = SimMasters::start(
            dir.path(),
            std::slice::from_ref(&home),
            Motion::Sine,
            1_000_000,
        )
        .expect("starting the simulated master");
        let cal = GelloCalibration::load(&masters.calibrations()[0]).unwrap();
        let port = SerialPort::open(&cal.port, cal.baud).unwrap();
        let arm = GelloArm::start(
            vca_hw_drivers::dynamixel::Bus::new(port),
            cal,
            Some(Duration::from_millis(4)),
        )
        .unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let s = loop {
            if let Some(s) = arm.latest() {
                break s;
            }
            assert!(Instant::now() < deadline, "no reading in 10 s");
            std::thread::sleep(Duration::from_millis(5));
        };
        // The reading is the script at the instant of its sync read (a few ms before its stamp).
        let mut want = [0.0; 7];
        scripted_pose(&home, s.stamp_ns, &mut want);
        for j in 0..6 {
            // One tick is 1.5 mrad; 50 ms of motion at most 0.012 rad.
            assert!(
                (s.joints[j] - want[j]).abs() < 0.015,
                "joint {j}: {s:?} vs {want:?}"
            );
        }
        assert!((s.gripper - want[6]).abs() < 0.02, "{s:?} vs {want:?}");
        assert!(masters.sync_reads()[0] >= 1);
    }
}
