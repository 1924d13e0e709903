//! Contact detection from torque feedback: steps, spikes, drift, speed, NaN, disarm/rearm and
//! the model-based variant.

use vca_rt_core::safety::contact::{ContactConfig, ContactDetector, ContactError};

const N: usize = 6;

fn config() -> ContactConfig<N> {
    // 50 per mille (5 % of rated torque), 100 when fast; K = 3; T = 0.2 s at 250 Hz.
    ContactConfig::uniform(50.0, 250)
}

/// A smooth "gravity" load that changes with the posture, with small deterministic noise.
fn load(t: usize, j: usize) -> f64 {
    let noise = (((t * 7919 + j * 104_729) % 97) as f64 / 97.0 - 0.5) * 10.0;
    200.0 * (0.002 * t as f64 + j as f64).sin() + noise
}

fn measured(t: usize, extra: impl Fn(usize) -> f64) -> [f64; N] {
    std::array::from_fn(|j| load(t, j) + extra(j))
}

const STILL: [f64; N] = [0.0; N];

#[test]
fn normal_operation_is_no_contact() {
    let mut d = ContactDetector::new(config()).unwrap();
    for t in 0..5000 {
        let s = d.update(&measured(t, |_| 0.0), &STILL);
        assert!(!s.contact, "t = {t}: {:?}", s.residual);
    }
    assert_eq!(d.counters().detections, 0);
}

#[test]
fn a_step_is_contact_on_the_kth_sample_and_a_short_spike_is_not() {
    let mut d = ContactDetector::new(config()).unwrap();
    for t in 0..500 {
        d.update(&measured(t, |_| 0.0), &STILL);
    }
    // A spike of 2 samples on joint 3: not contact (K = 3).
    for t in 500..502 {
        assert!(
            !d.update(&measured(t, |j| if j == 3 { 150.0 } else { 0.0 }), &STILL)
                .contact
        );
    }
    for t in 502..600 {
        assert!(!d.update(&measured(t, |_| 0.0), &STILL).contact, "t = {t}");
    }
    // A step of 80 on joint 4: the third sample is contact, on joint 4.
    let hit = |j: usize| if j == 4 { -80.0 } else { 0.0 };
    assert!(!d.update(&measured(600, hit), &STILL).contact);
    assert!(!d.update(&measured(601, hit), &STILL).contact);
    let s = d.update(&measured(602, hit), &STILL);
    assert!(s.contact);
    assert_eq!(s.joint, Some(4));
    assert!(s.residual[4] < -50.0);
    assert!(d.contact());
    assert_eq!(d.counters().detections, 1);
    // Held on: the filter absorbs it within a few time constants, and the condition clears.
    let mut cleared = None;
    for t in 603..1000 {
        if !d.update(&measured(t, hit), &STILL).contact {
            cleared.get_or_insert(t);
        }
    }
    let cleared = cleared.expect("a steady load is absorbed");
    assert!(cleared < 603 + 250, "cleared at {cleared}");
}

#[test]
fn force_building_slower_than_the_filter_is_not_detected() {
    // The documented limit of the low-pass model: 0.2 per mille per sample (50 per second).
    let mut d = ContactDetector::new(config()).unwrap();
    for t in 0..2000 {
        let ramp = 0.2 * t as f64;
        assert!(
            !d.update(&measured(t, |j| if j == 1 { ramp } else { 0.0 }), &STILL)
                .contact
        );
    }
    // The model-based variant sees it: the expected torque is the load alone.
    let mut m = ContactDetector::new(config()).unwrap();
    let mut first = None;
    for t in 0..2000 {
        let ramp = 0.2 * t as f64;
        let expected = measured(t, |_| 0.0);
        let s = m.update_with_model(
            &measured(t, |j| if j == 1 { ramp } else { 0.0 }),
            &STILL,
            &expected,
        );
        if s.contact {
            first.get_or_insert((t, s.joint));
        }
    }
    // Residual 0.2 t (noise cancels) passes 50 at t = 251; the third sample over is t = 253.
    assert_eq!(first, Some((253, Some(1))));
}

#[test]
fn moving_fast_uses_the_larger_threshold() {
    let step = |speed: f64| {
        let mut d = ContactDetector::new(config()).unwrap();
        for t in 0..300 {
            d.update(&measured(t, |_| 0.0), &[speed; N]);
        }
        let mut any = false;
        for t in 300..310 {
            any |= d
                .update(
                    &measured(t, |j| if j == 0 { 75.0 } else { 0.0 }),
                    &[speed; N],
                )
                .contact;
        }
        any
    };
    assert!(step(0.1), "slow: 75 > 50");
    assert!(!step(0.5), "fast: 75 < 100");
    assert!(!step(f64::NAN), "a NaN speed takes the fast threshold");
    assert!(step(-0.2), "at the slow speed exactly: slow");
}

#[test]
fn non_finite_samples_are_skipped_and_disarm_ignores_the_torque() {
    let mut d = ContactDetector::new(config()).unwrap();
    for t in 0..300 {
        d.update(&measured(t, |_| 0.0), &STILL);
    }
    for t in 300..310 {
        let mut m = measured(t, |_| 0.0);
        m[2] = f64::NAN;
        m[5] = f64::INFINITY;
        let s = d.update(&m, &STILL);
        assert!(!s.contact);
        assert_eq!(s.residual[2], 0.0);
    }
    assert_eq!(d.counters().non_finite, 20);
    assert!(d.expected().iter().all(|e| e.is_finite()));
    // A run over the threshold is broken by a skipped sample.
    let hit = |j: usize| if j == 0 { 200.0 } else { 0.0 };
    d.update(&measured(310, hit), &STILL);
    d.update(&measured(311, hit), &STILL);
    let mut m = measured(312, hit);
    m[0] = f64::NAN;
    d.update(&m, &STILL);
    assert!(!d.update(&measured(313, hit), &STILL).contact);
    // Quick stop: the torque drops to 0. Disarmed, that is no contact.
    d.disarm();
    for _ in 0..10 {
        let s = d.update(&[0.0; N], &STILL);
        assert!(!s.contact && !d.contact());
    }
    // Rearmed, the next sample seeds the filter: no step from the stale expectation.
    d.rearm();
    for _ in 0..10 {
        assert!(!d.update(&[0.0; N], &STILL).contact);
    }
    // Without the rearm (the filter still expecting the load), the same would be contact.
    let mut e = ContactDetector::new(config()).unwrap();
    for t in 0..300 {
        e.update(&measured(t, |_| 0.0), &STILL);
    }
    let mut seen = false;
    for _ in 0..3 {
        seen |= e.update(&[0.0; N], &STILL).contact;
    }
    assert!(seen);
}

#[test]
fn invalid_settings_are_refused() {
    let mut c = config();
    c.fast_threshold_permille[2] = 10.0;
    assert!(matches!(
        ContactDetector::new(c),
        Err(ContactError::Threshold { joint: 2, .. })
    ));
    let mut c = config();
    c.consecutive = 0;
    assert_eq!(
        ContactDetector::new(c).unwrap_err(),
        ContactError::Consecutive
    );
    let mut c = config();
    c.time_constant_s = 0.0;
    assert!(
        ContactDetector::new(c)
            .unwrap_err()
            .to_string()
            .contains("time_constant_s")
    );
    let mut c = config();
    c.threshold_permille[0] = f64::NAN;
    assert!(ContactDetector::new(c).is_err());
}
