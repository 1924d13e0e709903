//! Workspace box and table limits on the example UR5's left arm.

use std::path::Path;

use proptest::prelude::*;
use vca_robot::config::RobotConfig;
use vca_robot::kinematics::{ArmKinematics, MAX_JOINTS};
use vca_rt_core::safety::arm_distance::{MAX_POINTS, chain_points};
use vca_rt_core::safety::workspace::{
    Aabb, WorkspaceConfig, WorkspaceError, WorkspaceLimiter, WorkspaceVerdict,
};

fn left() -> ArmKinematics {
    let cfg =
        RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml"))
            .unwrap();
    ArmKinematics::from_config(&cfg, &cfg.arms[0]).unwrap()
}

fn q6(a: [f64; 6]) -> [f64; MAX_JOINTS] {
    let mut q = [0.0; MAX_JOINTS];
    q[..6].copy_from_slice(&a);
    q
}

/// A pose with the tool in front of the left arm, above the table.
const READY: [f64; 6] = [0.0, -1.2, 1.5, -1.9, -1.57, 0.0];

fn bounds() -> Aabb {
    Aabb {
        min: [-0.3, -0.2, -0.5],
        max: [0.8, 0.9, 0.9],
    }
}

fn limiter(config: WorkspaceConfig) -> WorkspaceLimiter {
    WorkspaceLimiter::new(left(), config).unwrap()
}

fn tool_z(q: &[f64; MAX_JOINTS]) -> f64 {
    left().forward(q).translation.vector.z
}

#[test]
fn a_command_below_the_table_is_scaled_back_to_it() {
    let kin = left();
    let ready = q6(READY);
    let z0 = tool_z(&ready);
    assert!(z0 > 0.1, "the ready pose is above the table: {z0}");
    // Table 5 cm under the tool (2 cm clearance): lowering the tool 10 cm must stop at 3 cm.
    let mut cfg = WorkspaceConfig::new(bounds(), z0 - 0.05);
    cfg.first_point = 6;
    let mut w = limiter(cfg);
    assert_eq!(w.violation(&ready), 0.0);
    // Find a joint step that lowers the tool about 10 cm: shoulder lift.
    let mut down = ready;
    down[1] += 0.15;
    let dz = tool_z(&down) - z0;
    assert!(dz < -0.06, "shoulder lift lowers the tool: {dz}");
    let out = w.enforce(&ready, &down);
    let WorkspaceVerdict::Scaled(pm) = out.verdict else {
        panic!("{:?}", out.verdict)
    };
    assert!((1..1000).contains(&pm));
    let z = kin.forward(&out.command).translation.vector.z;
    let floor = z0 - 0.05 + 0.02;
    assert!(z >= floor - 1e-12, "{z} under {floor}");
    assert!(
        z < floor + 0.001,
        "scaled to the boundary, not short of it: {z}"
    );
    assert_eq!(out.command_violation, 0.0);
    // A command inside passes unchanged.
    let mut up = ready;
    up[1] -= 0.05;
    let out = w.enforce(&ready, &up);
    assert_eq!((out.verdict, out.command), (WorkspaceVerdict::Passed, up));
    assert_eq!(w.counters().scaled, 1);
}

#[test]
fn outside_already_moves_back_in_only() {
    let ready = q6(READY);
    let z0 = tool_z(&ready);
    // The table 1 cm above the tool: outside by 3 cm (clearance 2 cm), beyond the 2 cm tolerance.
    let mut cfg = WorkspaceConfig::new(bounds(), z0 + 0.01);
    cfg.first_point = 6;
    let mut w = limiter(cfg);
    assert!((w.violation(&ready) - 0.03).abs() < 1e-9);
    let mut down = ready;
    down[1] += 0.05;
    let out = w.enforce(&ready, &down);
    assert_eq!((out.verdict, out.command), (WorkspaceVerdict::Held, ready));
    assert!(out.unkeepable());
    let mut up = ready;
    up[1] -= 0.01;
    let out = w.enforce(&ready, &up);
    assert_eq!(
        (out.verdict, out.command),
        (WorkspaceVerdict::Recovering, up)
    );
    assert!(out.command_violation < out.current_violation);
    assert_eq!(w.counters().recovering, 1);
    assert_eq!(w.counters().held, 1);
}

#[test]
fn points_along_the_arm_are_checked_too() {
    // A box whose top is just above the elbow at the ready pose: the tool is lower, so the tool
    // alone passes a command that lifts the elbow through the top; the full chain does not.
    let kin = left();
    let ready = q6(READY);
    let mut pts = [nalgebra::Vector3::zeros(); MAX_POINTS];
    chain_points(&kin, &ready, &mut pts);
    let elbow_z = pts[2].z;
    assert!(
        elbow_z > tool_z(&ready),
        "elbow above the tool at the ready pose"
    );
    let mut b = bounds();
    b.max[2] = elbow_z + 0.01;
    let mut lift = ready;
    lift[1] -= 0.1;
    chain_points(&kin, &lift, &mut pts);
    assert!(pts[2].z > b.max[2] && tool_z(&lift) < b.max[2]);
    let mut tool_only = WorkspaceConfig::new(b, -1.0);
    tool_only.first_point = 6;
    assert_eq!(
        limiter(tool_only).enforce(&ready, &lift).verdict,
        WorkspaceVerdict::Passed
    );
    let chain = WorkspaceConfig::new(b, -1.0);
    let out = limiter(chain).enforce(&ready, &lift);
    assert!(
        matches!(out.verdict, WorkspaceVerdict::Scaled(_)),
        "{:?}",
        out.verdict
    );
    chain_points(&kin, &out.command, &mut pts);
    assert!(pts[2].z <= b.max[2] + 1e-12);
}

#[test]
fn non_finite_input_never_panics_nor_passes() {
    let ready = q6(READY);
    let mut w = limiter(WorkspaceConfig::new(bounds(), -0.5));
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut q = ready;
        q[3] = bad;
        let out = w.enforce(&ready, &q);
        assert_eq!(
            (out.verdict, out.command),
            (WorkspaceVerdict::NonFinite, ready)
        );
        let out = w.enforce(&q, &ready);
        assert_eq!(
            (out.verdict, out.command),
            (WorkspaceVerdict::BadState, ready)
        );
        assert!(out.unkeepable());
        assert!(w.violation(&q).is_nan());
    }
    assert_eq!(w.counters().non_finite, 3);
    assert_eq!(w.counters().bad_state, 3);
}

#[test]
fn invalid_settings_are_refused() {
    let mut b = bounds();
    b.min[1] = 2.0;
    let e = WorkspaceLimiter::new(left(), WorkspaceConfig::new(b, 0.0)).unwrap_err();
    assert!(matches!(e, WorkspaceError::Bounds { axis: 1, .. }), "{e}");
    let mut c = WorkspaceConfig::new(bounds(), 0.0);
    c.search_steps = 0;
    assert_eq!(
        WorkspaceLimiter::new(left(), c).unwrap_err(),
        WorkspaceError::Steps(0)
    );
    let mut c = WorkspaceConfig::new(bounds(), f64::NAN);
    assert!(WorkspaceLimiter::new(left(), c).is_err());
    c.table_z = 0.0;
    c.table_clearance = -0.1;
    assert!(
        WorkspaceLimiter::new(left(), c)
            .unwrap_err()
            .to_string()
            .contains("table_clearance")
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// From a pose inside, whatever the commands (NaN included), the arm never leaves.
    #[test]
    fn random_commands_never_leave_the_workspace(
        steps in proptest::collection::vec(
            (proptest::array::uniform6(-0.3..0.3f64), 0usize..20),
            1..40,
        )
    ) {
        let mut w = limiter(WorkspaceConfig::new(bounds(), 0.0));
        let mut q = q6(READY);
        prop_assert_eq!(w.violation(&q), 0.0);
        for (dq, nan) in steps {
            let mut want = q;
            for k in 0..6 {
                want[k] += dq[k];
            }
            if nan < 6 {
                want[nan] = f64::NAN;
            }
            q = w.enforce(&q, &want).command;
            prop_assert_eq!(w.violation(&q), 0.0);
        }
    }
}
