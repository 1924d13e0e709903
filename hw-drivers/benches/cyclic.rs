//! Cost of one cyclic exchange for 14 axes (two buses of 6 joints + 1 gripper): per axis,
//! convert the target (rad or opening) to counts, build the RPDO1 frame (controlword + target),
//! then decode TPDO1 (statusword + position) and TPDO2 (velocity + torque) into feedback in
//! rad / rad/s. The transport is left out (see `udp_bus` and the virtual bus for it).
//!
//! Output: `name value unit` lines. Run with
//! `cargo bench -p vca-hw-drivers --bench cyclic`.

use std::hint::black_box;
use std::time::Instant;

use vca_hw_drivers::can::CanFrame;
use vca_hw_drivers::canopen::{Axis, AxisKind, GripperScale, JointScale, NodeId};

const AXES: usize = 14;
const WARMUP: usize = 10_000;
const ROUNDS: usize = 200_000;

fn axes() -> Vec<Axis> {
    (0..AXES)
        .map(|i| {
            let node = NodeId::new((i % 7) as u8 + 1).expect("node id");
            let kind = if i % 7 == 6 {
                AxisKind::Gripper(GripperScale::new(0, 10_000).expect("gripper"))
            } else {
                AxisKind::Joint(JointScale::new(4096, 100.0, i % 2 == 1, 0.1).expect("scale"))
            };
            let mut a = Axis::detached(node, kind);
            // Operation enabled, so that targets are taken.
            a.accept_tpdo1(&[0x37, 0x02, 0, 0, 0, 0], 1);
            a
        })
        .collect()
}

/// Feedback frames as the drives would send them.
fn feedback(k: usize) -> Vec<(CanFrame, CanFrame)> {
    (0..AXES)
        .map(|i| {
            let p = (1000 * i as i32 + k as i32).to_le_bytes();
            let v = (-(k as i32)).to_le_bytes();
            let t1 = CanFrame::standard(
                0x181 + (i % 7) as u16,
                &[0x37, 0x12, p[0], p[1], p[2], p[3]],
            )
            .expect("tpdo1");
            let t2 = CanFrame::standard(
                0x281 + (i % 7) as u16,
                &[v[0], v[1], v[2], v[3], 0x10, 0x00],
            )
            .expect("tpdo2");
            (t1, t2)
        })
        .collect()
}

fn main() {
    let mut axes = axes();
    let fb = feedback(3);
    let mut frames = [CanFrame::default(); AXES];
    let mut cycle = |k: usize, axes: &mut [Axis]| {
        let mut sum = 0.0;
        for (i, a) in axes.iter_mut().enumerate() {
            let target = 0.001 * (k % 1000) as f64 + 0.01 * i as f64;
            let counts = a.kind().to_counts(black_box(target)).expect("target");
            a.command_counts(counts);
            frames[i] = a.rpdo_frame();
        }
        for (a, (t1, t2)) in axes.iter_mut().zip(&fb) {
            a.accept_tpdo1(black_box(t1.data()), k as u64 + 2);
            a.accept_tpdo2(black_box(t2.data()), k as u64 + 2);
            sum += a.feedback().position + a.feedback().velocity;
        }
        black_box(&frames);
        sum
    };
    // Instruction counts: `VCA_CYCLIC_CYCLES=N valgrind --tool=callgrind <bench binary>` runs
    // exactly N cycles and nothing else; (Ir(N) - Ir(0)) / N is the cost of one cycle.
    if let Some(n) = std::env::var("VCA_CYCLIC_CYCLES")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        for k in 0..n {
            black_box(cycle(k, &mut axes));
        }
        return;
    }
    for k in 0..WARMUP {
        black_box(cycle(k, &mut axes));
    }
    let mut samples = Vec::with_capacity(20);
    for batch in 0..20 {
        let t = Instant::now();
        for k in 0..ROUNDS / 20 {
            black_box(cycle(WARMUP + batch * ROUNDS / 20 + k, &mut axes));
        }
        samples.push(t.elapsed().as_nanos() as f64 / (ROUNDS / 20) as f64);
    }
    samples.sort_by(f64::total_cmp);
    println!(
        "cyclic_exchange_14_axes_median {:.1} ns/cycle",
        samples[samples.len() / 2]
    );
    println!("cyclic_exchange_14_axes_min {:.1} ns/cycle", samples[0]);
    println!(
        "cyclic_exchange_per_axis_median {:.1} ns/axis",
        samples[samples.len() / 2] / AXES as f64
    );
}
