//! Perturbations of the executed command while the scripted expert demonstrates (DART, Laskey
//! et al. 2017): the arms are pushed off the expert's plan by a smooth random offset while the
//! recorded action stays the plan, so the demonstrations show states around the demonstrated
//! path and, for each, the command that leads back to it. Without them a noiseless simulation
//! records the same path every time and a policy trained on it has never seen the state its
//! own first small error leads to.
//!
//! The offset of each axis is a sum of [`TERMS`] sinusoids with random periods in
//! [`PERIOD_S`], random phases and amplitudes that give the configured RMS; it fades in over
//! [`RAMP_S`] so the first command does not jump. A gripper is only ever pushed towards closing
//! while the plan holds it open (above half open): a perturbed closing or closed gripper could
//! drop or miss what the plan grasps.

use std::f64::consts::TAU;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::scene::Scene;

/// Sinusoids per axis.
pub const TERMS: usize = 3;
/// Shortest and longest period of a sinusoid, s.
pub const PERIOD_S: (f64, f64) = (1.0, 4.0);
/// Time over which the offset fades in from zero, s.
pub const RAMP_S: f64 = 0.5;

/// How far to push the arms (the default: not at all).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PerturbConfig {
    /// RMS offset of every arm joint, rad (0: none).
    pub joint_rad: f64,
    /// Largest closing of an open gripper, fraction of its stroke in [0, 0.5].
    pub gripper: f64,
}

impl PerturbConfig {
    /// Whether it perturbs anything.
    pub fn is_active(&self) -> bool {
        self.joint_rad > 0.0 || self.gripper > 0.0
    }
}

/// One axis's offset: `(angular frequency rad/s, phase rad, amplitude)` per term.
#[derive(Debug, Clone, PartialEq)]
struct Axis {
    gripper: bool,
    terms: [(f64, f64, f64); TERMS],
}

/// The offsets of one episode (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct Perturbation {
    axes: Vec<Axis>,
}

impl Perturbation {
    /// The offsets of `scene`'s axes (per arm its joints, then its gripper) for `cfg`, drawn
    /// from `seed`.
    pub fn new(cfg: &PerturbConfig, scene: &Scene, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_da27_0ff5_e7a1);
        let mut axes = Vec::with_capacity(scene.dim());
        for arm in &scene.arms {
            for j in 0..=arm.joints() {
                let gripper = j == arm.joints();
                // A gripper's term is a raised cosine in [0, 1] scaled to the largest closing;
                // a joint's terms have RMS `joint_rad` together (each sinusoid: amplitude/sqrt 2).
                let amplitude = if gripper {
                    cfg.gripper.clamp(0.0, 0.5) / TERMS as f64
                } else {
                    cfg.joint_rad.max(0.0) * (2.0 / TERMS as f64).sqrt()
                };
                let terms = std::array::from_fn(|_| {
                    let period = rng.random_range(PERIOD_S.0..PERIOD_S.1);
                    (TAU / period, rng.random_range(0.0..TAU), amplitude)
                });
                axes.push(Axis { gripper, terms });
            }
        }
        Perturbation { axes }
    }

    /// Adds the offsets at simulated time `t_s` (s) to `command` (scene layout); axes beyond
    /// the scene's are left alone.
    pub fn apply(&self, t_s: f64, command: &mut [f64]) {
        let ramp = (t_s / RAMP_S).clamp(0.0, 1.0);
        let ramp = ramp * ramp * (3.0 - 2.0 * ramp);
        for (axis, c) in self.axes.iter().zip(command.iter_mut()) {
            if axis.gripper {
                if *c > 0.5 {
                    let closing: f64 = axis
                        .terms
                        .iter()
                        .map(|&(w, p, a)| a * 0.5 * (1.0 - (w * t_s + p).cos()))
                        .sum();
                    *c = (*c - ramp * closing).max(0.5);
                }
            } else {
                let offset: f64 = axis
                    .terms
                    .iter()
                    .map(|&(w, p, a)| a * (w * t_s + p).sin())
                    .sum();
                *c += ramp * offset;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use vca_robot::config::RobotConfig;

    use super::*;

    fn scene() -> Scene {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let config = RobotConfig::load(&root.join("config/sim.toml")).unwrap();
        Scene::from_config(&config).unwrap()
    }

    fn offsets(p: &Perturbation, t: f64, base: &[f64]) -> Vec<f64> {
        let mut c = base.to_vec();
        p.apply(t, &mut c);
        c.iter().zip(base).map(|(a, b)| a - b).collect()
    }

    #[test]
    fn joint_offsets_have_the_configured_size_and_grippers_only_close() {
        let scene = scene();
        let cfg = PerturbConfig {
            joint_rad: 0.01,
            gripper: 0.1,
        };
        let p = Perturbation::new(&cfg, &scene, 7);
        let open = vec![1.0; scene.dim()];
        let grippers: Vec<bool> = scene
            .arms
            .iter()
            .flat_map(|a| (0..=a.joints()).map(move |j| j == a.joints()))
            .collect();
        // Zero at the start, then the RMS over a long window near the configured one.
        assert!(offsets(&p, 0.0, &open).iter().all(|d| *d == 0.0));
        let (mut sq, mut n) = (0.0, 0);
        for k in 0..20_000 {
            let d = offsets(&p, 1.0 + f64::from(k) * 0.01, &open);
            for (d, g) in d.iter().zip(&grippers) {
                if *g {
                    assert!((-0.1..=0.0).contains(d), "gripper offset {d}");
                } else {
                    sq += d * d;
                    n += 1;
                }
            }
        }
        let rms = (sq / f64::from(n)).sqrt();
        assert!((0.007..0.013).contains(&rms), "joint RMS {rms}");
        // A closed or closing gripper is never touched.
        let closed = vec![0.3; scene.dim()];
        for (d, g) in offsets(&p, 2.5, &closed).iter().zip(&grippers) {
            if *g {
                assert_eq!(*d, 0.0);
            }
        }
    }

    #[test]
    fn offsets_are_smooth_and_differ_between_seeds() {
        let scene = scene();
        let cfg = PerturbConfig {
            joint_rad: 0.02,
            gripper: 0.0,
        };
        let a = Perturbation::new(&cfg, &scene, 1);
        let b = Perturbation::new(&cfg, &scene, 2);
        let zero = vec![0.0; scene.dim()];
        assert_ne!(offsets(&a, 3.0, &zero), offsets(&b, 3.0, &zero));
        // One servo period (2 ms) moves no offset by more than its largest slope allows
        // (3 terms of 0.016 rad at up to 6.3 rad/s, plus the fade-in: under 0.5 rad/s).
        let mut prev = offsets(&a, 0.0, &zero);
        for k in 1..5000 {
            let now = offsets(&a, f64::from(k) * 0.002, &zero);
            for (x, y) in now.iter().zip(&prev) {
                assert!((x - y).abs() < 1e-3, "step {}", (x - y).abs());
            }
            prev = now;
        }
        assert!(
            !PerturbConfig {
                joint_rad: 0.0,
                gripper: 0.0
            }
            .is_active()
        );
    }
}
