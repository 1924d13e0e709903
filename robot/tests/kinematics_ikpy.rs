//! rt-core's forward and inverse kinematics checked by `ikpy` (PyPI), an implementation nobody
//! here wrote, reading the example URDF itself (python/crosscheck/kinematics_ikpy.py).
//!
//! Needs the project venv (`scripts/setup-python`) or `VCA_PYTHON`; fails without one unless
//! `VCA_SKIP_PY_ORACLES=1` says to skip it on purpose.

use std::path::{Path, PathBuf};
use std::process::Command;

use vca_robot::config::RobotConfig;
use vca_robot::kinematics::{ArmKinematics, IkSettings};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Deterministic pseudo-random numbers in [0, 1) (SplitMix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn matrix(t: &nalgebra::Isometry3<f64>) -> Vec<Vec<f64>> {
    let m = t.to_homogeneous();
    (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect()
}

#[test]
fn ikpy_agrees_with_our_forward_and_inverse_kinematics() {
    let Some(python) = vca_test_support::oracle_python("the ikpy cross-check") else {
        return;
    };
    let cfg = RobotConfig::load(&root().join("config/robot.toml")).unwrap();
    let mut rng = Rng(7);
    let mut arms = Vec::new();
    for arm in &cfg.arms {
        let kin = ArmKinematics::from_config(&cfg, arm).unwrap();
        let random_q = |rng: &mut Rng| -> Vec<f64> {
            arm.joint
                .iter()
                .map(|j| {
                    // Within +-pi of zero and inside the limits: the region an arm works in.
                    let lo = j.position_min.max(-std::f64::consts::PI);
                    let hi = j.position_max.min(std::f64::consts::PI);
                    lo + (hi - lo) * rng.next()
                })
                .collect()
        };
        let mut fk = Vec::new();
        for _ in 0..200 {
            let q = random_q(&mut rng);
            fk.push(serde_json::json!({ "q": q, "pose": matrix(&kin.forward(&q)) }));
        }
        let mut ik = Vec::new();
        let mut converged = 0;
        for _ in 0..50 {
            let goal = random_q(&mut rng);
            let target = kin.forward(&goal);
            let seed: Vec<f64> = goal.iter().map(|g| g + 0.2 * (rng.next() - 0.5)).collect();
            let s = kin.inverse(&target, &seed, &IkSettings::default());
            if s.converged {
                converged += 1;
                ik.push(serde_json::json!({
                    "q": &s.q[..kin.joints()],
                    "target": matrix(&target),
                }));
            }
        }
        assert!(
            converged >= 48,
            "{}: IK converged {converged} of 50 times",
            arm.name
        );
        arms.push(serde_json::json!({
            "name": arm.name,
            "joints": kin.joints(),
            "base_elements": ["world", format!("{}_base_mount", arm.name), arm.base_link],
            "fk": fk,
            "ik": ik,
        }));
    }
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("kinematics.json");
    let urdf = cfg.urdf_path.canonicalize().unwrap();
    std::fs::write(
        &spec,
        serde_json::to_vec(&serde_json::json!({ "urdf": urdf, "arms": arms })).unwrap(),
    )
    .unwrap();
    let out = Command::new(&python)
        .arg(root().join("python/crosscheck/kinematics_ikpy.py"))
        .arg(&spec)
        .output()
        .expect("running the ikpy cross-check");
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{report}");
    assert!(out.status.success(), "ikpy disagrees:\n{report}");
}
