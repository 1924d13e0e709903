//! Recovery from a lost drive when the first bus restart does not succeed: the soak's e-stop
//! that never cleared (docs/reliability.md, "Soak").
//!
//! A `ClearFault` after `FeedbackLost` re-runs the lost drive's bus start-up, with a few
//! attempts. When every attempt fails (here: the drive is still absent; in the soak: SDO
//! transfers or enabling under frame loss and a loaded host), the master is left outside
//! `Operational`, no PDO flows on that bus and the feedback watchdog keeps `FeedbackLost`
//! present. A later `ClearFault`, once the drive is back, must start the bus again: before the
//! fix it only did so for an axis flagged lost by its heartbeat, which the failed start-up had
//! cleared, so the e-stop stayed latched for ever however often the operator cleared it.

mod common;
use common::rig::Rig;

use vca_protocol::msg::{CommandKind, EStopSource, RtState};

#[global_allocator]
static GLOBAL: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;

/// Both arms' home: the UR5 "ready" pose.
const HOME: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    0.0,
    1.0,
];

#[test]
fn a_clear_fault_after_a_bus_restart_that_gave_up_restarts_the_bus_again() {
    let mut rig = Rig::new(&HOME, "");
    rig.enable_and_home();
    rig.sim(0, |bus| {
        bus.drive_mut(2).unwrap().faults_mut().absent = true
    });
    let s = rig.until("EStop", 500, |s| s.state == RtState::EStop);
    assert_eq!(s.estop, EStopSource::FeedbackLost);

    // Cleared while the drive is still absent: every start-up attempt fails (boot-up and SDO
    // timeouts), and the bus is left not operational.
    // The operator clears every 200 ms (as the console and the soak do): the bus start-up is
    // re-run once the absent drive's heartbeat has timed out (its axis lost), which may be after
    // the feedback watchdog's e-stop.
    let mut restarting = false;
    for _ in 0..25 {
        rig.command(CommandKind::ClearFault);
        for _ in 0..50 {
            rig.cycle();
            if rig.last.is_some_and(|s| s.restarting[0]) {
                restarting = true;
                break;
            }
        }
        if restarting {
            break;
        }
    }
    assert!(
        restarting,
        "no bus restart within 5 s of ClearFault every 200 ms"
    );
    rig.until("the restart gave up", 2500, |s| !s.restarting[0]);
    rig.run(25);
    assert_eq!(rig.last.unwrap().state, RtState::EStop);

    // The drive is back; the operator clears again, every 200 ms as the console and the soak
    // do, for at most 12 s.
    rig.sim(0, |bus| {
        bus.drive_mut(2).unwrap().faults_mut().absent = false
    });
    let mut cleared = false;
    for _ in 0..60 {
        rig.command(CommandKind::ClearFault);
        rig.run(50);
        if rig.last.is_some_and(|s| s.state == RtState::Disabled) {
            cleared = true;
            break;
        }
    }
    let s = rig.last.unwrap();
    assert!(
        cleared,
        "still {:?} ({:?}) 12 s after the drive came back, restarting {:?}",
        s.state, s.estop, s.restarting
    );
    rig.command(CommandKind::Enable);
    let s = rig.until("Idle", 1000, |s| s.state == RtState::Idle);
    assert!(s.enabled[..14].iter().all(|e| *e));
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}
