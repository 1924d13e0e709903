//! Drive-up of 14 axes on two virtual buses and 10 s of cyclic exchange at 250 Hz in simulated
//! time; the limits of the simulated joints; the master never sends a target it was not asked
//! for, also with 1 % and 10 % frame loss.

mod common;

use common::*;
use vca_hw_drivers::can::FaultConfig;
use vca_hw_drivers::canopen::cia402::State;
use vca_hw_drivers::canopen::{AxisKind, MasterConfig, MasterPhase};

/// Runs cycles `k0..k0 + count` (cycle k's SYNC at `start_ns + k * period`); returns per cycle
/// the commanded counts per axis and checks every cycle's accounting and deadline.
fn run_cycles(rig: &mut Rig, k0: u64, count: u64, start_ns: u64, bases: &[f64]) -> Vec<[i32; 7]> {
    let mut commanded = Vec::new();
    let n = rig.nodes.len();
    for k in k0..k0 + count {
        let t0 = start_ns + k * PERIOD_NS;
        rig.master.transport_mut().idle_until(t0).unwrap();
        let mut targets = [0.0; 7];
        let mut counts = [0i32; 7];
        for i in 0..n {
            let kind = *rig.master.axes()[i].kind();
            targets[i] = target(i, k, bases[i], matches!(kind, AxisKind::Gripper(_)));
            counts[i] = kind.to_counts(targets[i]).unwrap();
        }
        rig.master.write_targets(&targets[..n]).unwrap();
        rig.master.send_sync().unwrap();
        let report = rig.master.read_feedback(t0 + DEADLINE_NS).unwrap();
        assert_eq!(report.expected, 2 * n as u16);
        assert!(
            rig.now() <= t0 + DEADLINE_NS,
            "read_feedback overran its deadline"
        );
        assert_eq!(report.lost, 0, "cycle {k}: a drive was reported lost");
        commanded.push(counts);
    }
    commanded
}

/// Every RPDO seen on the bus since `start_ns` carries the target commanded for its cycle (a
/// frame sent in cycle k arrives in [t0_k, t0_k + period)); `commanded[0]` is the cycle at
/// `start_ns`. Returns how many RPDOs were checked.
fn check_rpdos(rig: &mut Rig, start_ns: u64, commanded: &[[i32; 7]]) -> usize {
    let rpdos = rig.rpdos();
    let mut seen = 0;
    for &(ts, node, cw, t) in &rpdos {
        if ts < start_ns {
            continue;
        }
        let k = ((ts - start_ns) / PERIOD_NS) as usize;
        let i = rig.nodes.iter().position(|&n| n == node).unwrap();
        assert_eq!(cw, 0x0F, "cycle {k} node {node}: controlword");
        assert_eq!(
            t, commanded[k][i],
            "cycle {k} node {node}: a target that was not commanded"
        );
        seen += 1;
    }
    seen
}

fn bases(rig: &Rig) -> Vec<f64> {
    rig.master
        .axes()
        .iter()
        .map(|a| a.feedback().position)
        .collect()
}

fn first_cycle(rig: &Rig) -> u64 {
    rig.now().div_ceil(PERIOD_NS) * PERIOD_NS + PERIOD_NS
}

fn check_limits(rig: &Rig) {
    for d in rig.master.transport().sims().drives() {
        let j = d.joint();
        assert!(
            j.max_speed_seen <= j.limits.max_velocity * (1.0 + 1e-12),
            "node {}: speed",
            d.node().get()
        );
        assert!(
            j.max_acceleration_seen <= j.limits.max_acceleration * (1.0 + 1e-9),
            "node {}: acceleration",
            d.node().get()
        );
    }
}

#[test]
fn fourteen_axes_on_two_buses_drive_up_and_run_10_s_at_250_hz() {
    let mut rigs = [rig(MasterConfig::default()), rig(MasterConfig::default())];
    for r in &mut rigs {
        r.start();
        assert_eq!(r.master.phase(), MasterPhase::Operational);
        for (a, d) in r
            .master
            .axes()
            .iter()
            .zip(r.master.transport().sims().drives())
        {
            assert_eq!(a.feedback().state, Some(State::OperationEnabled));
            assert_eq!(d.state(), State::OperationEnabled);
            assert_eq!(d.od().get_u32(0x6061, 0), 8, "CSP");
            assert_eq!(d.od().get_u32(0x1006, 0), 4_000, "cycle period, us");
            assert_eq!(
                (
                    d.od().get_u32(0x60C2, 1),
                    d.od().get_u32(0x60C2, 2) as u8 as i8
                ),
                (40, -4)
            );
            assert_eq!(a.vendor_id(), Some(0x0FCA));
            // Nothing jumped: the target at enabling was the actual position.
            assert!((d.joint().position - d.config().initial_position).abs() < 1.0);
        }
        assert!(
            r.now() < 200_000_000,
            "drive-up took {} ms of simulated time",
            r.now() / 1_000_000
        );
    }
    let cycles = 2_500; // 10 s at 250 Hz
    let starts: Vec<u64> = rigs.iter().map(first_cycle).collect();
    let b: Vec<Vec<f64>> = rigs.iter().map(bases).collect();
    for r in &mut rigs {
        r.rpdos();
    }
    let mut checked = [0; 2];
    // Both buses advance together, 1 s at a time (each bus has its own clock).
    for chunk in 0..cycles / 250 {
        for (j, r) in rigs.iter_mut().enumerate() {
            let k0 = chunk * 250;
            let commanded = run_cycles(r, k0, 250, starts[j], &b[j]);
            checked[j] += check_rpdos(r, starts[j] + k0 * PERIOD_NS, &commanded);
        }
    }
    for (j, r) in rigs.iter_mut().enumerate() {
        assert_eq!(
            checked[j],
            2_500 * 7,
            "bus {j}: every RPDO seen and checked"
        );
        let stats = r.master.stats();
        assert_eq!(stats.cycles, cycles);
        assert_eq!(stats.expected, cycles * 14);
        assert_eq!(
            stats.received, stats.expected,
            "bus {j}: every feedback frame accounted for"
        );
        assert_eq!(
            (stats.lost, stats.late, stats.duplicates, stats.malformed),
            (0, 0, 0, 0)
        );
        // Cross-check from the device side: the drives sent what the master counted, plus the
        // TPDOs of the start-up's enabling cycles.
        let drives = r.master.transport().sims().drives();
        let sent: u64 = drives.iter().map(|d| d.counters().tpdos).sum();
        let startup_cycles = drives[0].counters().syncs - cycles;
        assert_eq!(sent, (cycles + startup_cycles) * 14);
        let load = r.bus.stats().load();
        assert!(load > 0.3 && load < 0.7, "bus load {load}");
        check_limits(r);
        // The joints followed: feedback near the last command (lag of a few cycles).
        for (i, a) in r.master.axes().iter().enumerate() {
            let want = target(i, cycles - 1, b[j][i], i == 6);
            // The joint lags the moving target by about two cycles (<= 1 rad/s * 8 ms).
            assert!(
                (a.feedback().position - want).abs() < 0.01,
                "axis {i}: {} vs {want}",
                a.feedback().position
            );
        }
    }
}

fn lossy_run(drop_probability: f64, seed: u64) {
    // 8 heartbeats in a row must be lost to call a drive lost.
    let config = MasterConfig {
        heartbeat_timeout_ns: 400_000_000,
        ..Default::default()
    };
    let nodes: Vec<u8> = (1..=7).collect();
    let mut r = rig_with(&nodes, &nodes, config, seed);
    r.start();
    r.set_faults(FaultConfig {
        drop_probability,
        ..FaultConfig::NONE
    });
    r.bus.reset_stats();
    let start = first_cycle(&r);
    let b = bases(&r);
    r.rpdos();
    let cycles = 1_000;
    let mut checked = 0;
    for chunk in 0..4 {
        let commanded = run_cycles(&mut r, chunk * 250, 250, start, &b);
        checked += check_rpdos(&mut r, start + chunk * 250 * PERIOD_NS, &commanded);
    }
    let stats = r.master.stats();
    let bus = r.bus.stats();
    assert_eq!(stats.cycles, cycles);
    assert_eq!(stats.expected, stats.received + stats.lost, "accounting");
    assert!(stats.lost > 0, "losses reported");
    // The master's count of missing TPDOs matches the bus's drops of TPDOs and SYNCs (a lost
    // SYNC costs every TPDO of its cycle). Roughly: p of the TPDOs plus 14 p per cycle.
    let expected_loss =
        stats.expected as f64 * (drop_probability + drop_probability * (1.0 - drop_probability));
    assert!(
        (stats.lost as f64) > 0.5 * expected_loss && (stats.lost as f64) < 1.5 * expected_loss,
        "lost {} expected about {expected_loss}",
        stats.lost
    );
    assert!(bus.dropped > 0);
    let per_axis: u64 = r.master.axes().iter().map(|a| a.tpdos_lost()).sum();
    assert!(per_axis >= stats.lost, "per-axis counts cover the cycles'");
    // Every RPDO that got through carried a commanded target; some did not get through.
    assert!(
        checked < 1_000 * 7 && checked > 1_000 * 7 * 8 / 10,
        "checked {checked}"
    );
    check_limits(&r);
    assert!(
        r.master
            .axes()
            .iter()
            .all(|a| !a.is_lost() && a.is_enabled())
    );
}

#[test]
fn one_percent_frame_loss() {
    lossy_run(0.01, 11);
}

#[test]
fn ten_percent_frame_loss() {
    // Checked with seeds 100..110 too; two are kept for CI time.
    for seed in [12, 13] {
        lossy_run(0.10, seed);
    }
}

#[test]
fn simulated_joints_respect_their_limits_on_a_step_command() {
    let mut r = rig(MasterConfig::default());
    r.start();
    let start = first_cycle(&r);
    let b = bases(&r);
    // A 1 rad step on every joint (the gripper: fully open): far beyond what one cycle allows.
    let step: Vec<f64> = b
        .iter()
        .enumerate()
        .map(|(i, &x)| if i == 6 { 1.0 } else { x + 1.0 })
        .collect();
    for k in 0..500 {
        let t0 = start + k * PERIOD_NS;
        r.master.transport_mut().idle_until(t0).unwrap();
        r.master.write_targets(&step).unwrap();
        r.master.send_sync().unwrap();
        r.master.read_feedback(t0 + DEADLINE_NS).unwrap();
    }
    check_limits(&r);
    for (a, d) in r
        .master
        .axes()
        .iter()
        .zip(r.master.transport().sims().drives())
    {
        let j = d.joint();
        assert!(
            j.max_speed_seen > 0.99 * j.limits.max_velocity,
            "node {}: the speed limit was reached",
            d.node().get()
        );
        assert!(j.max_acceleration_seen > 0.99 * j.limits.max_acceleration);
        let want = step[usize::from(d.node().get()) - 1];
        assert!(
            (a.feedback().position - want).abs() < 1e-3,
            "node {} arrived",
            d.node().get()
        );
        // The feedback velocity never exceeded the limit either.
        assert!(f64::from(a.feedback().velocity_counts.abs()) <= j.limits.max_velocity + 1.0);
    }
}
