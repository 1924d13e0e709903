//! Compute per call of the lifecycle and the safety modules, printed, not asserted (the machine
//! is shared and noisy). Run in release:
//! `cargo test --release -p vca-rt-core --test safety_timing -- --ignored --nocapture`.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use vca_robot::config::RobotConfig;
use vca_robot::kinematics::{ArmKinematics, MAX_JOINTS};
use vca_rt_core::lifecycle::{Lifecycle, LifecycleConfig, TickInput};
use vca_rt_core::safety::arm_distance::{ArmDistanceConfig, ArmDistanceGuard};
use vca_rt_core::safety::contact::{ContactConfig, ContactDetector};
use vca_rt_core::safety::watchdog::SafetyWatchdogs;
use vca_rt_core::safety::workspace::{Aabb, WorkspaceConfig, WorkspaceLimiter, WorkspaceVerdict};

/// Median and largest ns per call of `f` over `n` calls.
fn time(name: &str, n: usize, mut f: impl FnMut(usize)) {
    let mut ns = Vec::with_capacity(n);
    for i in 0..n {
        let t = Instant::now();
        f(i);
        ns.push(t.elapsed().as_nanos() as u64);
    }
    ns.sort_unstable();
    println!(
        "{name:<44} p50 {:>7} ns  p99 {:>7} ns  max {:>7} ns",
        ns[n / 2],
        ns[n * 99 / 100],
        ns[n - 1]
    );
}

#[test]
#[ignore = "timing report: run in release with --ignored --nocapture"]
fn safety_compute_per_tick() {
    let cfg =
        RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml"))
            .unwrap();
    let left = ArmKinematics::from_config(&cfg, &cfg.arms[0]).unwrap();
    let right = ArmKinematics::from_config(&cfg, &cfg.arms[1]).unwrap();
    let bounds = Aabb {
        min: [-0.3, -0.9, -0.5],
        max: [0.8, 0.9, 0.9],
    };
    let mut q = [[0.0; MAX_JOINTS]; 2];
    q[0][..6].copy_from_slice(&[-0.3, -1.2, 1.5, -1.9, -1.57, 0.0]);
    q[1][..6].copy_from_slice(&[0.3, -1.2, 1.5, -1.9, -1.57, 0.0]);
    let n = 20_000;

    let mut life = Lifecycle::new(LifecycleConfig::for_servo_rate(250)).unwrap();
    let input = TickInput::default();
    time("lifecycle tick", n, |_| {
        black_box(life.tick(black_box(&input)));
    });
    let mut dogs = SafetyWatchdogs::<14>::new(&cfg.watchdogs, 250).unwrap();
    time("watchdogs tick (14 drives)", n, |i| {
        black_box(dogs.tick(i as u64 * 4_000_000, black_box(&[true; 14])));
    });
    let mut contact = ContactDetector::<6>::new(ContactConfig::uniform(50.0, 250)).unwrap();
    time("contact update (6 joints)", n, |i| {
        black_box(contact.update(black_box(&[(i % 7) as f64; 6]), &[0.0; 6]));
    });
    let mut ws = WorkspaceLimiter::new(left.clone(), WorkspaceConfig::new(bounds, 0.0)).unwrap();
    let inside = q[0];
    time("workspace enforce, inside (points 2..6)", n, |_| {
        black_box(ws.enforce(&inside, black_box(&inside)));
    });
    let mut below = inside;
    below[1] += 1.0;
    time("workspace enforce, scaled back (points 2..6)", n, |_| {
        black_box(ws.enforce(&inside, black_box(&below)));
    });
    let mut tool = WorkspaceConfig::new(bounds, 0.0);
    tool.first_point = 6;
    let mut wt = WorkspaceLimiter::new(left.clone(), tool).unwrap();
    time("workspace enforce, scaled back (tool only)", n, |_| {
        black_box(wt.enforce(&inside, black_box(&below)));
    });
    // A realistic scale-back: one servo step (0.01 rad) that crosses the table plane, which lies
    // 0.3 mm under the lowest checked point.
    let lowest = |w: &WorkspaceLimiter, q: &[f64; MAX_JOINTS]| {
        // The violation against a table far above gives the lowest point's height.
        let mut c = *w.config();
        c.table_z = 10.0;
        c.table_clearance = 0.0;
        c.bounds.max[2] = 20.0;
        10.0 - WorkspaceLimiter::new(left.clone(), c).unwrap().violation(q)
    };
    let mut step = inside;
    step[1] += 0.01;
    for first_point in [2, 6] {
        let mut c = WorkspaceConfig::new(bounds, 0.0);
        c.first_point = first_point;
        let probe = WorkspaceLimiter::new(left.clone(), c).unwrap();
        c.table_z = lowest(&probe, &inside) - c.table_clearance - 0.0003;
        let mut w = WorkspaceLimiter::new(left.clone(), c).unwrap();
        let out = w.enforce(&inside, &step);
        assert!(
            matches!(out.verdict, WorkspaceVerdict::Scaled(_)),
            "{:?}",
            out.verdict
        );
        time(
            &format!("workspace enforce, 0.01 rad step (points {first_point}..6)"),
            n,
            |_| {
                black_box(w.enforce(&inside, black_box(&step)));
            },
        );
    }
    let mut dist =
        ArmDistanceGuard::new([left, right], ArmDistanceConfig::uniform(0.05, 0.05, 0.0)).unwrap();
    time("arm distance enforce (6 x 6 capsule pairs)", n, |_| {
        black_box(dist.enforce(&q, black_box(&q), false));
    });
}
