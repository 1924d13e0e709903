//! SDO aborts, timeouts and segmented transfers; heartbeat loss; EMCY -> fault -> reset ->
//! enabled; bus-off; a drive that never enables; the gripper; the bus-load ceiling. All on a
//! virtual bus in simulated time.

mod common;

use std::time::Duration;

use common::*;
use vca_hw_drivers::can::{BitRate, VirtualBus, VirtualBusConfig};
use vca_hw_drivers::canopen::cia402::State;
use vca_hw_drivers::canopen::sdo::SdoError;
use vca_hw_drivers::canopen::{
    AbortCode, BusMaster, Cia402Gripper, ConfigError, CyclicError, Gripper, MasterConfig,
    ObjectAddr, StartupError,
};
use vca_sim_mock::faults::codes;

/// One cycle holding every axis where it is (or at `override_`), SYNC at `t0`.
fn cycle(r: &mut Rig, t0: u64, targets: &[f64]) -> vca_hw_drivers::canopen::CycleReport {
    r.master.transport_mut().idle_until(t0).unwrap();
    r.master.write_targets(targets).unwrap();
    r.master.send_sync().unwrap();
    r.master.read_feedback(t0 + DEADLINE_NS).unwrap()
}

fn holding(r: &Rig) -> Vec<f64> {
    r.master
        .axes()
        .iter()
        .map(|a| a.feedback().position)
        .collect()
}

fn started() -> Rig {
    let mut r = rig(MasterConfig::default());
    r.start();
    r
}

#[test]
fn sdo_abort_for_an_unknown_object_is_named() {
    let mut r = started();
    let e = r
        .master
        .sdo_read(2, ObjectAddr::new(0x2345, 0))
        .unwrap_err();
    assert_eq!(
        e,
        SdoError::Aborted {
            node: node(3),
            addr: ObjectAddr::new(0x2345, 0),
            code: AbortCode::NO_OBJECT
        }
    );
    assert_eq!(
        e.to_string(),
        "SDO node 3, object 0x2345:00: aborted: object does not exist in the object dictionary (abort code 0x06020000)"
    );
    // Sub-index, read-only, wrong length.
    let e = r
        .master
        .sdo_read(0, ObjectAddr::new(0x1018, 9))
        .unwrap_err();
    assert!(
        matches!(
            e,
            SdoError::Aborted {
                code: AbortCode::NO_SUB_INDEX,
                ..
            }
        ),
        "{e}"
    );
    let e = r
        .master
        .sdo_write(0, ObjectAddr::new(0x6041, 0), &[0, 0])
        .unwrap_err();
    assert!(
        matches!(
            e,
            SdoError::Aborted {
                code: AbortCode::READ_ONLY,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("attempt to write a read only object")
    );
    let e = r
        .master
        .sdo_write(0, ObjectAddr::new(0x6040, 0), &[0, 0, 0, 0])
        .unwrap_err();
    assert!(
        matches!(
            e,
            SdoError::Aborted {
                code: AbortCode::TOO_LONG,
                ..
            }
        ),
        "{e}"
    );
    // A value the drive refuses: an unsupported mode.
    let e = r
        .master
        .sdo_write(0, ObjectAddr::new(0x6060, 0), &[3])
        .unwrap_err();
    assert!(
        matches!(
            e,
            SdoError::Aborted {
                code: AbortCode::INVALID_VALUE,
                ..
            }
        ),
        "{e}"
    );
    // A mapping change on a running PDO is refused.
    let e = r
        .master
        .sdo_write(0, ObjectAddr::new(0x1A00, 0), &[0])
        .unwrap_err();
    assert!(
        matches!(
            e,
            SdoError::Aborted {
                code: AbortCode::DEVICE_STATE,
                ..
            }
        ),
        "{e}"
    );
    // The channel still works afterwards.
    assert_eq!(
        r.master.sdo_read(0, ObjectAddr::new(0x6061, 0)).unwrap(),
        &[8]
    );
}

#[test]
fn segmented_transfer_of_the_device_name() {
    let mut r = started();
    let want = r.master.transport().sims().drives()[4]
        .config()
        .device_name
        .clone();
    assert!(want.len() > 40);
    let got = r
        .master
        .sdo_read(4, ObjectAddr::new(0x1008, 0))
        .unwrap()
        .to_vec();
    assert_eq!(String::from_utf8(got).unwrap(), want);
    // Segmented download: accepted into a writable object? 0x1008 is constant: refused at
    // initiation, named.
    let e = r
        .master
        .sdo_write(
            4,
            ObjectAddr::new(0x1008, 0),
            b"a much longer name than four bytes",
        )
        .unwrap_err();
    assert!(
        matches!(
            e,
            SdoError::Aborted {
                code: AbortCode::READ_ONLY,
                ..
            }
        ),
        "{e}"
    );
    // A 4-byte value sent as 5 bytes goes segmented and is refused by its announced size.
    let e = r
        .master
        .sdo_write(4, ObjectAddr::new(0x607A, 0), &[1, 2, 3, 4, 5])
        .unwrap_err();
    assert!(
        matches!(
            e,
            SdoError::Aborted {
                code: AbortCode::TOO_LONG,
                ..
            }
        ),
        "{e}"
    );
    // A segmented download that completes, read back segmented.
    let label = b"left arm, wrist roll joint (axis 5 of 7)";
    let addr = ObjectAddr::new(vca_sim_mock::drives::APPLICATION_LABEL, 0);
    r.master.sdo_write(4, addr, label).unwrap();
    assert_eq!(r.master.sdo_read(4, addr).unwrap(), label);
    assert_eq!(
        r.master.transport().sims().drives()[4]
            .od()
            .entry(addr)
            .unwrap()
            .data,
        label
    );
}

#[test]
fn sdo_timeout_names_the_absent_node_and_the_object() {
    let nodes: Vec<u8> = (1..=7).collect();
    let present: Vec<u8> = nodes.iter().copied().filter(|&n| n != 3).collect();
    let mut r = rig_with(&nodes, &present, MasterConfig::default(), 1);
    let t = r.now();
    let e = r.master.run_startup(Duration::from_secs(5)).unwrap_err();
    match e {
        StartupError::Sdo(SdoError::Timeout {
            node: n,
            addr,
            attempts,
            timeout_ms,
        }) => {
            assert_eq!(n, node(3));
            assert_eq!(addr, ObjectAddr::new(0x1000, 0));
            assert_eq!((attempts, timeout_ms), (3, 50));
        }
        other => panic!("expected an SDO timeout, got {other}"),
    }
    // Boot timeout (500 ms) + 3 attempts of 50 ms.
    let took = r.now() - t;
    assert!((650_000_000..700_000_000).contains(&took), "took {took} ns");
    // Directly, on a started bus, for a node that went silent.
    let mut r = started();
    r.master
        .transport_mut()
        .sims_mut()
        .drive_mut(6)
        .unwrap()
        .faults_mut()
        .absent = true;
    let e = r
        .master
        .sdo_read(5, ObjectAddr::new(0x1018, 1))
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "SDO node 6, object 0x1018:01: no response after 3 attempt(s) of 50 ms each"
    );
}

#[test]
fn heartbeat_loss_is_detected_within_the_timeout() {
    let mut r = started();
    let config = *r.master.config();
    let mut t0 = r.now().div_ceil(PERIOD_NS) * PERIOD_NS + PERIOD_NS;
    for _ in 0..50 {
        let h = holding(&r);
        assert_eq!(cycle(&mut r, t0, &h).lost, 0);
        t0 += PERIOD_NS;
    }
    let silenced = r.now();
    r.master
        .transport_mut()
        .sims_mut()
        .drive_mut(4)
        .unwrap()
        .faults_mut()
        .heartbeat_silent = true;
    let detected = loop {
        let h = holding(&r);
        let rep = cycle(&mut r, t0, &h);
        if rep.lost != 0 {
            assert_eq!(rep.lost, 1 << 3, "only node 4");
            break r.now();
        }
        assert!(r.now() - silenced < 1_000_000_000, "never detected");
        t0 += PERIOD_NS;
    };
    let after = detected - silenced;
    // The last heartbeat came at most one producer period before silencing; detection follows
    // the timeout within one servo cycle.
    let hb = u64::from(config.drive_heartbeat_ms) * 1_000_000;
    assert!(
        after + hb >= config.heartbeat_timeout_ns,
        "too early: {after} ns"
    );
    assert!(
        after <= config.heartbeat_timeout_ns + PERIOD_NS,
        "too late: {after} ns"
    );
    assert!(r.master.axes()[3].is_lost());
    // Its PDOs still flow: lost means its heartbeat, not its feedback.
    assert_eq!(r.master.stats().lost, 0);
}

#[test]
fn emcy_fault_then_explicit_reset_then_enabled_again() {
    let mut r = started();
    let mut t0 = r.now().div_ceil(PERIOD_NS) * PERIOD_NS + PERIOD_NS;
    for _ in 0..10 {
        let h = holding(&r);
        cycle(&mut r, t0, &h);
        t0 += PERIOD_NS;
    }
    let before = r.master.transport().sims().drives()[1].joint().position;
    r.master
        .transport_mut()
        .sims_mut()
        .inject_fault(2, codes::OVER_CURRENT);
    let h = holding(&r);
    let rep = cycle(&mut r, t0, &h);
    t0 += PERIOD_NS;
    assert_eq!(rep.faulted, 1 << 1);
    assert_eq!(rep.not_enabled, 1 << 1);
    let (emcy, n) = r.master.axes()[1].last_emcy();
    let emcy = emcy.unwrap();
    assert_eq!((emcy.code, emcy.register, n), (0x2310, 0x03, 1));
    assert_eq!(emcy.name(), "continuous over-current");
    // No reset without the explicit command: still in fault 50 cycles later.
    for _ in 0..50 {
        let h = holding(&r);
        let rep = cycle(&mut r, t0, &h);
        assert_eq!(rep.faulted, 1 << 1);
        t0 += PERIOD_NS;
    }
    assert_eq!(
        r.master.transport().sims().drives()[1].state(),
        State::Fault
    );
    assert_eq!(
        r.master.transport().sims().drives()[1]
            .od()
            .get_u32(0x603F, 0),
        0x2310
    );
    r.master.recover(1);
    let mut cycles = 0;
    loop {
        let h = holding(&r);
        let rep = cycle(&mut r, t0, &h);
        t0 += PERIOD_NS;
        cycles += 1;
        if rep.not_enabled == 0 {
            break;
        }
        assert!(cycles < 20, "not re-enabled");
    }
    let d = &r.master.transport().sims().drives()[1];
    assert_eq!(d.state(), State::OperationEnabled);
    assert_eq!(d.od().get_u32(0x603F, 0), 0, "error code cleared");
    let (emcy, n) = r.master.axes()[1].last_emcy();
    assert_eq!((emcy.unwrap().code, n), (0, 2), "error reset EMCY");
    assert!((d.joint().position - before).abs() < 50.0, "nothing jumped");
    // The recovery was one-off: a second fault stays until the next explicit recover.
    r.master
        .transport_mut()
        .sims_mut()
        .inject_fault(2, codes::FOLLOWING_ERROR);
    for _ in 0..50 {
        let h = holding(&r);
        let rep = cycle(&mut r, t0, &h);
        assert_eq!(
            rep.faulted,
            1 << 1,
            "a fault was reset without an operator command"
        );
        t0 += PERIOD_NS;
    }
    assert_eq!(
        r.master.axes()[1].last_emcy().0.unwrap().name(),
        "following error"
    );
}

#[test]
fn bus_off_is_reported() {
    let mut r = started();
    let t0 = r.now().div_ceil(PERIOD_NS) * PERIOD_NS + PERIOD_NS;
    let h = holding(&r);
    cycle(&mut r, t0, &h);
    r.bus.force_bus_off();
    let e = r.master.write_targets(&h).unwrap_err();
    assert!(matches!(e, CyclicError::BusOff), "{e}");
    assert_eq!(e.to_string(), "CAN bus-off");
    let e = r.master.send_sync().unwrap_err();
    assert!(matches!(e, CyclicError::BusOff), "{e}");
    r.bus.recover();
    r.master.write_targets(&h).unwrap();
}

#[test]
fn a_drive_that_never_enables_fails_start_up_with_its_state() {
    let mut r = rig(MasterConfig::default());
    r.master
        .transport_mut()
        .sims_mut()
        .drive_mut(5)
        .unwrap()
        .faults_mut()
        .never_enable = true;
    match r.master.run_startup(Duration::from_secs(5)).unwrap_err() {
        StartupError::EnableTimeout {
            node: n,
            state,
            timeout_ms,
        } => {
            assert_eq!(
                (n, state, timeout_ms),
                (node(5), Some(State::SwitchedOn), 1_000)
            );
        }
        other => panic!("{other}"),
    }
}

#[test]
fn a_faulted_drive_fails_start_up_unless_told_to_reset() {
    let mut r = rig(MasterConfig::default());
    r.master.transport_mut().idle_until(2_000_000).unwrap(); // booted
    r.master
        .transport_mut()
        .sims_mut()
        .inject_fault(6, codes::OVER_TEMPERATURE);
    match r.master.run_startup(Duration::from_secs(5)).unwrap_err() {
        StartupError::Fault { node: n, .. } => assert_eq!(n, node(6)),
        other => panic!("{other}"),
    }
    let config = MasterConfig {
        reset_faults_at_startup: true,
        ..Default::default()
    };
    let mut r = rig(config);
    r.master.transport_mut().idle_until(2_000_000).unwrap();
    r.master
        .transport_mut()
        .sims_mut()
        .inject_fault(6, codes::OVER_TEMPERATURE);
    r.start();
    assert!(r.master.axes().iter().all(|a| a.is_enabled()));
}

#[test]
fn gripper_opens_through_the_trait() {
    let mut r = started();
    let g = 6;
    let mut t0 = r.now().div_ceil(PERIOD_NS) * PERIOD_NS + PERIOD_NS;
    {
        let gripper = Cia402Gripper::new(&mut r.master, g).unwrap();
        assert!(gripper.position().unwrap().abs() < 0.01, "starts closed");
    }
    assert!(
        Cia402Gripper::new(&mut r.master, 0).is_err(),
        "a joint is no gripper"
    );
    for _ in 0..200 {
        r.master.transport_mut().idle_until(t0).unwrap();
        let mut gripper = Cia402Gripper::new(&mut r.master, g).unwrap();
        gripper.set_position(0.8).unwrap();
        assert!(gripper.set_position(f64::NAN).is_err());
        r.master.send_targets().unwrap();
        r.master.send_sync().unwrap();
        r.master.read_feedback(t0 + DEADLINE_NS).unwrap();
        t0 += PERIOD_NS;
    }
    let gripper = Cia402Gripper::new(&mut r.master, g).unwrap();
    assert!((gripper.position().unwrap() - 0.8).abs() < 0.001);
    assert!((r.master.transport().sims().drives()[6].joint().position - 8_000.0).abs() < 1.0);
}

#[test]
fn a_configuration_that_overloads_the_bus_is_refused() {
    let bus = VirtualBus::new(VirtualBusConfig::default()).unwrap();
    let kinds = axis_kinds(&[1, 2, 3, 4, 5, 6, 7]);
    let clock = bus.clock().clone();
    let fast = MasterConfig {
        servo_period_ns: 2_000_000,
        ..Default::default()
    };
    match BusMaster::new(bus.attach(), clock.clone(), fast, &kinds).unwrap_err() {
        ConfigError::BusOverload { load, ceiling } => {
            assert!(load > 1.0 && ceiling == 0.7, "{load}")
        }
        other => panic!("{other}"),
    }
    let ok = MasterConfig::default();
    let load = ok.bus_load(7);
    assert!(
        load > 0.55 && load < 0.7,
        "docs/design.md: about 60 % at 250 Hz: {load}"
    );
    let slow = MasterConfig {
        bit_rate: BitRate::classic(500_000),
        ..Default::default()
    };
    assert!(matches!(
        BusMaster::new(bus.attach(), clock.clone(), slow, &kinds),
        Err(ConfigError::BusOverload { .. })
    ));
    let odd = MasterConfig {
        servo_period_ns: 4_000_001,
        ..Default::default()
    };
    assert!(matches!(
        BusMaster::new(bus.attach(), clock.clone(), odd, &kinds),
        Err(ConfigError::ServoPeriod(_))
    ));
    let dup = [kinds[0], kinds[0]];
    assert!(matches!(
        BusMaster::new(bus.attach(), clock, ok, &dup),
        Err(ConfigError::DuplicateNode(_))
    ));
}

#[test]
fn nmt_stop_and_reset_node_are_noticed_and_the_master_heartbeat_runs() {
    use vca_hw_drivers::canopen::NmtCommand;
    use vca_sim_mock::SimNmt;
    let mut r = started();
    let mut t0 = r.now().div_ceil(PERIOD_NS) * PERIOD_NS + PERIOD_NS;
    let _ = r.rpdos();
    let since = r.now();
    for _ in 0..100 {
        let h = holding(&r);
        assert_eq!(cycle(&mut r, t0, &h).received, 14);
        t0 += PERIOD_NS;
    }
    // The master's heartbeat (id 127) every 100 ms: 4 in 400 ms.
    let mut beats = 0;
    while let Some(f) = vca_hw_drivers::can::CanTransport::try_recv(&mut r.monitor).unwrap() {
        if f.frame.id().as_raw() == 0x77F && f.timestamp_ns >= since {
            assert_eq!(f.frame.data(), &[0x05]);
            beats += 1;
        }
    }
    assert!((4..=5).contains(&beats), "{beats} master heartbeats");
    // Stopped: node 3 sends no more PDOs; the loss shows per cycle.
    r.master.nmt(NmtCommand::Stop, Some(node(3))).unwrap();
    let h = holding(&r);
    cycle(&mut r, t0, &h);
    t0 += PERIOD_NS;
    assert_eq!(
        r.master.transport().sims().drives()[2].nmt(),
        SimNmt::Stopped
    );
    let h = holding(&r);
    let rep = cycle(&mut r, t0, &h);
    t0 += PERIOD_NS;
    assert_eq!((rep.received, rep.complete & (1 << 2)), (12, 0));
    // Reset node: the boot-up in operation means its configuration is gone: lost.
    r.master.nmt(NmtCommand::ResetNode, Some(node(3))).unwrap();
    let h = holding(&r);
    let rep = cycle(&mut r, t0, &h);
    assert_eq!(rep.lost, 1 << 2);
    assert_eq!(
        r.master.transport().sims().drives()[2].nmt(),
        SimNmt::PreOperational
    );
    // The other drives keep going.
    assert_eq!(rep.received, 12);
}

const SEEDS: [u64; 8] = [99, 1, 2, 3, 4, 5, 6, 7];

#[test]
fn start_up_survives_ten_percent_frame_loss_by_retrying() {
    for seed in SEEDS {
        start_up_under_loss(seed);
    }
}

fn start_up_under_loss(seed: u64) {
    let nodes: Vec<u8> = (1..=7).collect();
    // About 250 SDO transfers, each failing an attempt with p = 1 - 0.9^2 = 0.19: with the
    // default 2 retries about one transfer per start-up would fail; 8 retries make it ~1e-4.
    let config = MasterConfig {
        sdo_retries: 8,
        ..Default::default()
    };
    let mut r = rig_with(&nodes, &nodes, config, seed);
    r.set_faults(vca_hw_drivers::can::FaultConfig {
        drop_probability: 0.10,
        ..Default::default()
    });
    r.start();
    assert!(
        r.bus.stats().dropped > 20,
        "frames were lost: {}",
        r.bus.stats().dropped
    );
    assert!(r.master.axes().iter().all(|a| a.is_enabled()));
    for d in r.master.transport().sims().drives() {
        assert_eq!(
            d.od().get_u32(0x1A01, 2),
            0x6077_0010,
            "node {}: TPDO2 mapped",
            d.node().get()
        );
        assert_eq!(d.od().get_u32(0x6061, 0), 8);
    }
}

#[test]
fn a_failed_start_up_can_be_restarted() {
    let mut r = rig(MasterConfig::default());
    r.master
        .transport_mut()
        .sims_mut()
        .drive_mut(2)
        .unwrap()
        .faults_mut()
        .absent = true;
    let e = r.master.run_startup(Duration::from_secs(5)).unwrap_err();
    assert!(
        matches!(e, StartupError::Sdo(SdoError::Timeout { node: n, .. }) if n == node(2)),
        "{e}"
    );
    r.master
        .transport_mut()
        .sims_mut()
        .drive_mut(2)
        .unwrap()
        .faults_mut()
        .absent = false;
    r.master.restart();
    r.start();
    assert!(r.master.axes().iter().all(|a| a.is_enabled()));
}
