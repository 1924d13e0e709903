//! ACT temporal ensembling checked three ways: hand-computed cases, LeRobot's online algorithm
//! (`ACTTemporalEnsembler.update`, re-implemented here from its description) and a direct
//! reference loop over fuzzed streams with gaps and late chunks.

// Joint-indexed parallel arrays (position, velocity, limits) read clearer by index.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{Lcg, chunk, reference_ensemble};
use vca_protocol::msg::{ActionChunk, ActionSpace};
use vca_rt_core::chunk::{ACT_COEFF, Aggregator, Inbox, InboxConfig, TemporalEnsembler};

fn inbox<const K: usize, const S: usize>(dim: usize) -> Inbox<K, 4, S> {
    Inbox::new(InboxConfig::new(dim, ActionSpace::JointPositions, 50.0))
}

fn at<const K: usize, const S: usize>(
    e: &TemporalEnsembler,
    inbox: &Inbox<K, 4, S>,
    tick: u64,
) -> Option<f64> {
    let mut out = [0.0; 4];
    e.aggregate(inbox, tick, &mut out).then_some(out[0])
}

#[test]
fn two_overlapping_chunks_by_hand() {
    let mut inbox = inbox::<8, 8>(1);
    let e = TemporalEnsembler::default();
    inbox.accept(&chunk(0, 0, 8, 1, |_, _| 1.0), 0).unwrap();
    inbox.accept(&chunk(1, 2, 8, 1, |_, _| 2.0), 2).unwrap();
    // Tick 1: the first chunk alone.
    assert_eq!(at(&e, &inbox, 1), Some(1.0));
    // Tick 3: (1 * 1 + 2 * e^-0.01) / (1 + e^-0.01): the OLDER chunk weighs more.
    let v = at(&e, &inbox, 3).unwrap();
    assert!((v - 1.497_500_020_833_125).abs() < 1e-12, "{v}");
    // Tick 8: the first chunk ended at 7, the second alone.
    assert_eq!(at(&e, &inbox, 8), Some(2.0));
    assert_eq!(at(&e, &inbox, 10), None);
}

#[test]
fn three_overlapping_chunks_by_hand() {
    let mut inbox = inbox::<8, 8>(1);
    let e = TemporalEnsembler::new(ACT_COEFF);
    inbox.accept(&chunk(0, 0, 8, 1, |_, _| 1.0), 0).unwrap();
    inbox.accept(&chunk(1, 1, 8, 1, |_, _| 2.0), 1).unwrap();
    inbox.accept(&chunk(2, 2, 8, 1, |_, _| 4.0), 2).unwrap();
    // (1 + 2 e^-0.01 + 4 e^-0.02) / (1 + e^-0.01 + e^-0.02).
    let v = at(&e, &inbox, 2).unwrap();
    assert!((v - 2.323_339_055_413_059).abs() < 1e-12, "{v}");
    // With m = ln 2 the weights are 1, 1/2, 1/4: (1 + 1 + 1) / 1.75 = 12/7.
    let e = TemporalEnsembler::new(std::f64::consts::LN_2);
    let v = at(&e, &inbox, 2).unwrap();
    assert!((v - 12.0 / 7.0).abs() < 1e-12, "{v}");
    // At tick 8 only the two later chunks cover: weights 1, 1/2 ((2 + 2) / 1.5).
    let v = at(&e, &inbox, 8).unwrap();
    assert!((v - 8.0 / 3.0).abs() < 1e-12, "{v}");
    // m = 0 is the plain mean; m < 0 favours the newest.
    let v = at(&TemporalEnsembler::new(0.0), &inbox, 2).unwrap();
    assert!((v - 7.0 / 3.0).abs() < 1e-12, "{v}");
    let v = at(&TemporalEnsembler::new(-std::f64::consts::LN_2), &inbox, 2).unwrap();
    assert!((v - (1.0 + 4.0 + 16.0) / 7.0).abs() < 1e-12, "{v}");
}

/// LeRobot's `ACTTemporalEnsembler`: one chunk per step, running weighted averages of the
/// remaining ticks with per-tick counts, weights `exp(-m i)` and their cumulative sums.
struct LeRobotEnsembler {
    weights: Vec<f64>,
    cumsum: Vec<f64>,
    /// Ensembled actions for the coming ticks (row per tick).
    ensembled: Vec<Vec<f64>>,
    /// How many chunks contributed to each row.
    count: Vec<usize>,
}

impl LeRobotEnsembler {
    fn new(m: f64, chunk_size: usize) -> Self {
        let weights: Vec<f64> = (0..chunk_size).map(|i| (-m * i as f64).exp()).collect();
        let cumsum = weights
            .iter()
            .scan(0.0, |s, w| {
                *s += w;
                Some(*s)
            })
            .collect();
        Self {
            weights,
            cumsum,
            ensembled: Vec::new(),
            count: Vec::new(),
        }
    }

    /// `update(actions)`: takes the new chunk's rows, returns the action to execute now.
    fn update(&mut self, actions: Vec<Vec<f64>>) -> Vec<f64> {
        let k = actions.len();
        if self.ensembled.is_empty() {
            self.ensembled = actions;
            self.count = vec![1; k];
        } else {
            for (i, row) in self.ensembled.iter_mut().enumerate() {
                let c = self.count[i];
                for (j, v) in row.iter_mut().enumerate() {
                    *v = (*v * self.cumsum[c - 1] + actions[i][j] * self.weights[c])
                        / self.cumsum[c];
                }
                self.count[i] = (c + 1).min(k);
            }
            self.ensembled.push(actions[k - 1].clone());
            self.count.push(1);
        }
        self.count.remove(0);
        self.ensembled.remove(0)
    }
}

#[test]
fn matches_lerobot_online_ensembler() {
    const K: usize = 10;
    let mut rng = Lcg(7);
    for m in [ACT_COEFF, 0.3, 0.0] {
        let mut inbox = inbox::<K, K>(3);
        let e = TemporalEnsembler::new(m);
        let mut lerobot = LeRobotEnsembler::new(m, K);
        for tick in 0..200u64 {
            let values: Vec<f32> = (0..K * 3)
                .map(|_| (rng.next_f64() * 2.0 - 1.0) as f32)
                .collect();
            let c = ActionChunk {
                actions: values.clone(),
                ..chunk(tick, tick, K as u32, 3, |_, _| 0.0)
            };
            inbox.accept(&c, tick).unwrap();
            let rows = values
                .chunks(3)
                .map(|r| r.iter().map(|v| f64::from(*v)).collect())
                .collect();
            let expected = lerobot.update(rows);
            let mut out = [0.0; 4];
            assert!(e.aggregate(&inbox, tick, &mut out));
            for j in 0..3 {
                assert!(
                    (out[j] - expected[j]).abs() < 1e-9,
                    "m {m} tick {tick} value {j}: {} vs {}",
                    out[j],
                    expected[j]
                );
            }
        }
    }
}

#[test]
fn matches_the_reference_on_fuzzed_streams_with_gaps_and_late_chunks() {
    const K: usize = 16;
    let mut rng = Lcg(11);
    for m in [ACT_COEFF, 0.1, 0.0, -0.05] {
        let mut inbox = inbox::<K, 64>(2);
        let e = TemporalEnsembler::new(m);
        let mut accepted: Vec<ActionChunk> = Vec::new();
        let mut seq = 0;
        let mut last_t_obs = 0;
        let mut compared = 0;
        for now in 0..600u64 {
            // About one chunk in three ticks, observed 0..8 ticks before it arrives, of
            // varying length; some go stale and are rejected (and must not count).
            if rng.next_f64() < 0.35 {
                let t_obs = now.saturating_sub(rng.below(9)).max(last_t_obs);
                let len = 1 + rng.below(K as u64) as u32;
                let mut c = chunk(seq, t_obs, len, 2, |_, _| 0.0);
                for v in &mut c.actions {
                    *v = (rng.next_f64() * 4.0 - 2.0) as f32;
                }
                seq += 1;
                if inbox.accept(&c, now).is_ok() {
                    last_t_obs = t_obs;
                    accepted.push(c);
                }
            }
            let refs: Vec<&ActionChunk> = accepted.iter().collect();
            let expected = reference_ensemble(&refs, now, m);
            let mut out = [0.0; 4];
            let got = e.aggregate(&inbox, now, &mut out);
            assert_eq!(got, expected.is_some(), "m {m} tick {now}");
            if let Some(expected) = expected {
                compared += 1;
                for j in 0..2 {
                    assert!((out[j] - expected[j]).abs() < 1e-9, "m {m} tick {now}");
                }
            }
        }
        assert!(compared > 300, "too few covered ticks: {compared}");
        assert!(inbox.rejections().stale > 0, "no stale chunk was exercised");
    }
}
