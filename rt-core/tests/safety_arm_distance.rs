//! Arm-to-arm distance: the closed-form segment distance against brute-force sampling, the chain
//! points from forward kinematics, and the guard on the example bimanual UR5.

use std::path::Path;

use nalgebra::Vector3;
use proptest::prelude::*;
use vca_robot::config::RobotConfig;
use vca_robot::kinematics::{ArmKinematics, MAX_JOINTS};
use vca_rt_core::safety::arm_distance::{
    ArmDistanceConfig, ArmDistanceGuard, ArmDistanceVerdict, MAX_POINTS, chain_points,
    segment_distance,
};

fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}

/// The smallest distance over an (n+1) x (n+1) grid of parameters.
fn brute(
    p0: &Vector3<f64>,
    p1: &Vector3<f64>,
    q0: &Vector3<f64>,
    q1: &Vector3<f64>,
    n: usize,
) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..=n {
        let a = p0 + (p1 - p0) * (i as f64 / n as f64);
        for j in 0..=n {
            let b = q0 + (q1 - q0) * (j as f64 / n as f64);
            best = best.min((a - b).norm());
        }
    }
    best
}

fn check_against_brute(p0: Vector3<f64>, p1: Vector3<f64>, q0: Vector3<f64>, q1: Vector3<f64>) {
    let n = 60;
    let c = segment_distance(&p0, &p1, &q0, &q1);
    assert!(
        (0.0..=1.0).contains(&c.s) && (0.0..=1.0).contains(&c.t),
        "{c:?}"
    );
    let at = ((p0 + (p1 - p0) * c.s) - (q0 + (q1 - q0) * c.t)).norm();
    assert!((at - c.distance).abs() < 1e-12, "{c:?}");
    let b = brute(&p0, &p1, &q0, &q1, n);
    // Exact is never above any sample; the grid's nearest sample is within half a step of the
    // true closest parameters in each direction.
    let slack = ((p1 - p0).norm() + (q1 - q0).norm()) / (2.0 * n as f64) + 1e-12;
    assert!(
        c.distance <= b + 1e-12,
        "exact {} > brute {b}: {p0} {p1} {q0} {q1}",
        c.distance
    );
    assert!(
        b - c.distance <= slack,
        "brute {b} - exact {} > {slack}",
        c.distance
    );
}

#[test]
fn segment_distance_special_cases() {
    let o = v(0.0, 0.0, 0.0);
    let x = v(1.0, 0.0, 0.0);
    let cases = [
        // crossing at a right angle, 1 m apart
        (
            v(-1.0, 0.0, 0.0),
            x,
            v(0.0, -1.0, 1.0),
            v(0.0, 1.0, 1.0),
            1.0,
        ),
        // parallel, overlapping
        (o, x, v(0.5, 1.0, 0.0), v(2.0, 1.0, 0.0), 1.0),
        // parallel, disjoint along the axis: end to end
        (o, x, v(2.0, 1.0, 0.0), v(3.0, 1.0, 0.0), 2f64.sqrt()),
        // collinear, disjoint
        (o, x, v(2.0, 0.0, 0.0), v(3.0, 0.0, 0.0), 1.0),
        // collinear, overlapping
        (o, x, v(0.5, 0.0, 0.0), v(3.0, 0.0, 0.0), 0.0),
        // anti-parallel
        (o, x, v(3.0, 0.5, 0.0), v(-2.0, 0.5, 0.0), 0.5),
        // point and segment, inside and beyond the end
        (v(0.5, 2.0, 0.0), v(0.5, 2.0, 0.0), o, x, 2.0),
        (o, x, v(3.0, 0.0, 0.0), v(3.0, 0.0, 0.0), 2.0),
        // two points
        (o, o, v(0.0, 3.0, 4.0), v(0.0, 3.0, 4.0), 5.0),
        // clamped on both: skew segments whose lines meet outside both
        (o, x, v(2.0, 1.0, 0.0), v(2.0, 2.0, 0.0), 2f64.sqrt()),
        // touching at an end point
        (o, x, x, v(1.0, 1.0, 0.0), 0.0),
    ];
    for (p0, p1, q0, q1, want) in cases {
        let c = segment_distance(&p0, &p1, &q0, &q1);
        assert!(
            (c.distance - want).abs() < 1e-12,
            "{p0} {p1} {q0} {q1}: {c:?}"
        );
        // Symmetric in the two segments and in their directions.
        let r = segment_distance(&q1, &q0, &p1, &p0);
        assert!((r.distance - want).abs() < 1e-12);
        check_against_brute(p0, p1, q0, q1);
    }
    let nan = v(f64::NAN, 0.0, 0.0);
    assert!(segment_distance(&nan, &x, &o, &x).distance.is_nan());
    assert!(
        segment_distance(&o, &x, &o, &v(f64::INFINITY, 0.0, 0.0))
            .distance
            .is_nan()
    );
}

fn point() -> impl Strategy<Value = Vector3<f64>> {
    (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(x, y, z)| v(x, y, z))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn segment_distance_matches_brute_force(
        p0 in point(), p1 in point(), q0 in point(), q1 in point(),
        squash in 0usize..4, k in -1.0..1.0f64,
    ) {
        // Also near-degenerate shapes: a nearly parallel pair, a tiny segment.
        let (p1, q1) = match squash {
            1 => (p1, q0 + (p1 - p0) * k),
            2 => (p0 + (p1 - p0) * 1e-7, q1),
            _ => (p1, q1),
        };
        check_against_brute(p0, p1, q0, q1);
    }
}

fn robot() -> (ArmKinematics, ArmKinematics) {
    let cfg =
        RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml"))
            .unwrap();
    (
        ArmKinematics::from_config(&cfg, &cfg.arms[0]).unwrap(),
        ArmKinematics::from_config(&cfg, &cfg.arms[1]).unwrap(),
    )
}

fn q6(a: [f64; 6]) -> [f64; MAX_JOINTS] {
    let mut q = [0.0; MAX_JOINTS];
    q[..6].copy_from_slice(&a);
    q
}

#[test]
fn chain_points_are_the_joint_origins() {
    let (left, _) = robot();
    let mut pts = [Vector3::zeros(); MAX_POINTS];
    let mut links = None::<[f64; 6]>;
    for q in [
        [0.0; 6],
        [0.3, -1.1, 1.4, -0.2, 0.5, 0.7],
        [-2.0, 0.4, -2.5, 1.9, -0.8, 3.0],
    ] {
        let n = chain_points(&left, &q6(q), &mut pts);
        assert_eq!(n, 7);
        // Joint 0 (shoulder pan) sits on the base, d1 above it, whatever the angles.
        assert!(
            (pts[0] - v(0.0, 0.35, 0.089159)).norm() < 1e-12,
            "{}",
            pts[0]
        );
        assert!((pts[6] - left.forward(&q).translation.vector).norm() < 1e-12);
        // Rigid links: consecutive distances never change.
        let mut l = [0.0; 6];
        for k in 0..6 {
            l[k] = (pts[k + 1] - pts[k]).norm();
        }
        if let Some(prev) = links {
            for k in 0..6 {
                assert!((prev[k] - l[k]).abs() < 1e-12, "link {k}");
            }
        }
        links = Some(l);
    }
    let l = links.unwrap();
    // The UR5's shoulder offset, then upper arm and forearm lengths (with their offsets).
    assert!((l[0] - 0.13585).abs() < 1e-9, "{l:?}");
    assert!(
        (l[1] - (0.425f64.powi(2) + 0.1197f64.powi(2)).sqrt()).abs() < 1e-9,
        "{l:?}"
    );
    assert!((l[2] - 0.39225).abs() < 1e-9, "{l:?}");
}

fn guard() -> ArmDistanceGuard {
    let (l, r) = robot();
    ArmDistanceGuard::new([l, r], ArmDistanceConfig::uniform(0.05, 0.05, 0.0)).unwrap()
}

#[test]
fn the_guard_holds_an_approach_and_lets_the_arms_part() {
    let mut g = guard();
    let right = q6([0.0, -1.2, 1.5, -0.3, 0.0, 0.0]);
    let mut left = q6([0.0, -1.2, 1.5, -0.3, 0.0, 0.0]);
    let start = g.clearance(&[left, right], false);
    assert!(start.margin > 0.0, "{start:?}");
    // Swing the left arm toward the right one in 0.01 rad steps.
    let mut held_at = None;
    for k in 0..300 {
        let mut want = left;
        want[0] -= 0.01;
        let out = g.enforce(&[left, right], &[want, right], false);
        assert!(!out.unkeepable());
        match out.verdict {
            ArmDistanceVerdict::Passed => left = out.command[0],
            ArmDistanceVerdict::Held => {
                assert_eq!(out.command, [left, right], "held = the current positions");
                assert!(out.desired.margin < 0.0);
                held_at.get_or_insert(k);
            }
            v => panic!("{v:?}"),
        }
        assert!(g.clearance(&[left, right], false).margin >= 0.0);
    }
    let held_at = held_at.expect("the approach was held");
    assert!(held_at > 10, "held only once close: {held_at}");
    assert_eq!(g.counters().held, 300 - held_at as u64);
    // Moving apart passes.
    let mut apart = left;
    apart[0] += 0.05;
    let out = g.enforce(&[left, right], &[apart, right], false);
    assert_eq!(out.verdict, ArmDistanceVerdict::Passed);
    // A handover: both arms swing in and their tools meet in the middle. Without the flag the
    // approach stops at the normal minimum; with it, the tools come closer.
    let approach = |g: &mut ArmDistanceGuard, handover: bool| {
        let mut q = [
            q6([0.0, -1.2, 1.5, -0.3, 0.0, 0.0]),
            q6([0.0, -1.2, 1.5, -0.3, 0.0, 0.0]),
        ];
        let mut last = None;
        for _ in 0..200 {
            let mut want = q;
            want[0][0] -= 0.005;
            want[1][0] += 0.005;
            let out = g.enforce(&q, &want, handover);
            if out.verdict == ArmDistanceVerdict::Held {
                last.get_or_insert(out.desired.pair);
            }
            q = out.command;
        }
        (g.clearance(&q, false), last)
    };
    let (normal, pair) = approach(&mut g, false);
    let (close, _) = approach(&mut g, true);
    assert!(normal.clearance >= 0.05 - 1e-9, "{normal:?}");
    assert!(
        normal.clearance < 0.06,
        "stopped near the minimum: {normal:?}"
    );
    // Held on a pair with the right arm's tool segment (5 of 0..6).
    assert_eq!(pair.map(|p| p.1), Some(5));
    assert!(
        close.clearance < normal.clearance - 1e-3,
        "{close:?} vs {normal:?}"
    );
    assert!(close.clearance >= -1e-9, "{close:?}");
    // Non-finite commands are held; a non-finite state passes only a clear command.
    let mut bad = left;
    bad[2] = f64::NAN;
    let out = g.enforce(&[left, right], &[bad, right], false);
    assert_eq!(
        (out.verdict, out.command),
        (ArmDistanceVerdict::NonFinite, [left, right])
    );
    let out = g.enforce(&[bad, right], &[apart, right], false);
    assert_eq!(
        (out.verdict, out.command),
        (ArmDistanceVerdict::BadState, [apart, right])
    );
    assert!(out.unkeepable());
}

#[test]
fn invalid_settings_are_refused() {
    let (l, r) = robot();
    let mut c = ArmDistanceConfig::uniform(0.05, 0.05, 0.1);
    assert!(ArmDistanceGuard::new([l.clone(), r.clone()], c).is_err());
    c = ArmDistanceConfig::uniform(0.05, 0.05, 0.0);
    c.radii[1][3] = -0.1;
    let e = ArmDistanceGuard::new([l, r], c).unwrap_err();
    assert!(e.to_string().contains("arm 1 segment 3"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// From a clear start, whatever the commands, the arms never get too close.
    #[test]
    fn random_commands_never_bring_the_arms_too_close(
        steps in proptest::collection::vec(
            (proptest::array::uniform6(-0.15..0.15f64), proptest::array::uniform6(-0.15..0.15f64)),
            1..40,
        )
    ) {
        let mut g = guard();
        let mut q = [q6([-0.4, -1.2, 1.5, -0.3, 0.0, 0.0]), q6([0.4, -1.2, 1.5, -0.3, 0.0, 0.0])];
        prop_assert!(g.clearance(&q, false).margin >= 0.0);
        for (da, db) in steps {
            let mut want = q;
            for k in 0..6 {
                want[0][k] += da[k];
                want[1][k] += db[k];
            }
            q = g.enforce(&q, &want, false).command;
            prop_assert!(g.clearance(&q, false).margin >= 0.0);
        }
    }
}
