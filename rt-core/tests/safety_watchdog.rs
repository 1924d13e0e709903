//! The watchdogs: deadlines on ns timestamps, missed-PDO counting, chunk age, and the report the
//! lifecycle and executor path read.

use vca_robot::config::Watchdogs;
use vca_rt_core::safety::watchdog::{
    ChunkAgeWatchdog, Deadline, FeedbackWatchdog, Freshness, SafetyWatchdogs, WatchdogError,
};

const MS: u64 = 1_000_000;

#[test]
fn deadline_goes_stale_after_the_timeout_and_counts_transitions() {
    let mut d = Deadline::new("x", 100 * MS).unwrap();
    assert_eq!(d.check(0), Freshness::NeverSeen);
    assert_eq!(d.check(10 * MS), Freshness::NeverSeen);
    d.feed(10 * MS);
    assert_eq!(d.check(10 * MS), Freshness::Fresh);
    assert_eq!(
        d.check(110 * MS),
        Freshness::Fresh,
        "exactly at the timeout: fresh"
    );
    assert_eq!(d.check(110 * MS + 1), Freshness::Stale);
    assert_eq!(d.check(500 * MS), Freshness::Stale);
    assert_eq!(d.counters().losses, 1);
    assert_eq!(d.counters().recoveries, 1);
    d.feed(600 * MS);
    assert_eq!(d.check(650 * MS), Freshness::Fresh);
    assert_eq!(d.counters().recoveries, 2);
    assert_eq!(d.age_ns(650 * MS), Some(50 * MS));
    // An older feed is ignored and counted; a check before the newest feed reads age 0.
    d.feed(300 * MS);
    assert_eq!(d.age_ns(650 * MS), Some(50 * MS));
    assert_eq!(d.check(590 * MS), Freshness::Fresh);
    assert_eq!(d.counters().non_monotonic, 2);
    d.reset();
    assert_eq!(d.check(650 * MS), Freshness::NeverSeen);
    assert_eq!(Deadline::new("y", 0), Err(WatchdogError::ZeroTimeout("y")));
}

#[test]
fn feedback_is_lost_after_n_consecutive_missed_cycles() {
    assert_eq!(FeedbackWatchdog::<2>::cycles_for(20, 250), Ok(5));
    assert_eq!(FeedbackWatchdog::<2>::cycles_for(10, 250), Ok(3));
    assert_eq!(
        FeedbackWatchdog::<2>::cycles_for(20, 0),
        Err(WatchdogError::ZeroRate)
    );
    let mut w = FeedbackWatchdog::<3>::new(3).unwrap();
    // Never heard from: not lost, not all fresh.
    assert_eq!(w.cycle(&[true, true, false]), None);
    assert!(!w.all_fresh());
    assert_eq!(w.states()[2], Freshness::NeverSeen);
    assert_eq!(w.cycle(&[true, true, true]), None);
    assert!(w.all_fresh());
    // Drive 1 misses two cycles, then answers: never lost (not consecutive enough).
    for _ in 0..2 {
        assert_eq!(w.cycle(&[true, false, true]), None);
    }
    assert_eq!(w.missed()[1], 2);
    assert_eq!(w.cycle(&[true, true, true]), None);
    assert_eq!(w.missed()[1], 0);
    // Three in a row: lost, and stays lost while missing.
    for _ in 0..2 {
        assert_eq!(w.cycle(&[true, false, true]), None);
    }
    assert_eq!(w.cycle(&[true, false, true]), Some(1));
    assert_eq!(w.cycle(&[false, false, true]), Some(1));
    assert_eq!(w.counters().losses, 1);
    assert_eq!(w.cycle(&[true, true, true]), None);
    assert!(w.all_fresh());
    assert_eq!(w.counters().losses, 1);
    assert_eq!(w.counters().recoveries, 4, "3 first answers + 1 recovery");
}

#[test]
fn chunk_age_rejects_old_chunks_and_tracks_the_newest() {
    let mut c = ChunkAgeWatchdog::new(2500 * MS).unwrap();
    assert_eq!(c.check(0), Freshness::NeverSeen);
    assert!(c.admit(1000 * MS, 3000 * MS).is_ok());
    let e = c.admit(1000 * MS, 3500 * MS + 1).unwrap_err();
    assert_eq!(e.age_ns, 2500 * MS + 1);
    assert!(e.to_string().contains("ns"));
    assert_eq!(c.rejected(), 1);
    assert_eq!(c.check(3000 * MS), Freshness::Fresh);
    assert_eq!(c.age_ns(3000 * MS), Some(2000 * MS));
    assert_eq!(c.check(3600 * MS), Freshness::Stale);
    assert_eq!(c.counters().losses, 1);
    // A chunk from the future (clock skew) has age 0 and is admitted.
    assert!(c.admit(4000 * MS, 3600 * MS).is_ok());
    assert_eq!(c.check(3600 * MS), Freshness::Fresh);
}

#[test]
fn the_report_maps_each_loss_to_its_reaction() {
    let cfg = Watchdogs::default();
    let mut w = SafetyWatchdogs::<2>::new(&cfg, 250).unwrap();
    let all = [true, true];
    // Nothing heard yet: not communicating, no loss; worker and operator absent.
    let r = w.tick(0, &all);
    assert!(!r.communicating && !r.feedback_lost);
    assert!(r.hold && r.finish_then_hold && r.chunk_stale);
    let mut t = 0;
    let feed = |w: &mut SafetyWatchdogs<2>, t: u64| {
        w.drive_heartbeat.iter_mut().for_each(|d| d.feed(t));
        w.worker.feed(t);
        w.operator.feed(t);
    };
    feed(&mut w, t);
    w.chunk.admit(t, t).unwrap();
    let r = w.tick(t, &all);
    assert!(r.communicating && r.worker_alive && r.operator_present);
    assert!(!r.hold && !r.finish_then_hold && !r.chunk_stale && !r.feedback_lost);
    // The operator stops: hold after 1 s; nothing else changes.
    for _ in 0..300 {
        t += 4 * MS;
        w.drive_heartbeat.iter_mut().for_each(|d| d.feed(t));
        w.worker.feed(t);
        let r = w.tick(t, &all);
        assert_eq!(r.hold, t > 1000 * MS, "t = {t}");
        assert!(!r.finish_then_hold && r.communicating);
    }
    assert_eq!(w.operator.counters().losses, 1);
    // The worker stops: finish then hold after 2 s.
    let t0 = t;
    feed(&mut w, t);
    for _ in 0..600 {
        t += 4 * MS;
        w.drive_heartbeat.iter_mut().for_each(|d| d.feed(t));
        w.operator.feed(t);
        let r = w.tick(t, &all);
        assert_eq!(r.finish_then_hold, t - t0 > 2000 * MS, "t = {t}");
        assert_eq!(r.worker_alive, !r.finish_then_hold);
        assert!(!r.hold);
    }
    // Drive 1 misses 5 PDOs (20 ms at 250 Hz): lost on the fifth.
    feed(&mut w, t);
    for k in 1..=5 {
        t += 4 * MS;
        feed(&mut w, t);
        let r = w.tick(t, &[true, false]);
        assert_eq!(r.feedback_lost, k == 5, "k = {k}");
        assert_eq!(r.lost_drive, (k == 5).then_some(1));
    }
    // Drive 0's heartbeat stops (PDOs still arrive): lost after 100 ms.
    let t1 = t;
    for _ in 0..40 {
        t += 4 * MS;
        w.drive_heartbeat[1].feed(t);
        let r = w.tick(t, &all);
        assert_eq!(r.lost_drive, (t - t1 > 100 * MS).then_some(0), "t = {t}");
        assert_eq!(r.communicating, t - t1 <= 100 * MS);
    }
    let bad = Watchdogs {
        operator_heartbeat_ms: 0,
        ..Watchdogs::default()
    };
    assert_eq!(
        SafetyWatchdogs::<2>::new(&bad, 250).unwrap_err(),
        WatchdogError::ZeroTimeout("operator_heartbeat_ms")
    );
}
