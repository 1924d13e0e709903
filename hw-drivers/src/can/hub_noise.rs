//! CAN noise a [`UdpHub`](super::UdpHub) can add to what it relays (soak and fault tests):
//! frames lost, frames duplicated, packets delayed. Decided per frame (loss, duplication) or per
//! relayed packet (delay), the same for every receiver (on a real bus a lost frame is lost for
//! all), from a seeded generator, so a run is repeatable for a given arrival order.
//!
//! This is the cross-process counterpart of the in-process [`FaultConfig`](super::FaultConfig)
//! of the [`VirtualBus`](super::VirtualBus); there is no corruption here, since the hub would
//! relay a corrupted frame that the CRC of a real bus would have dropped (that is frame loss).

use std::time::Duration;

use super::cannelloni::{self, PacketBuilder};
use super::error::CanError;

/// Noise added by a hub (none by default). Probabilities in `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HubNoise {
    /// Probability that a frame is lost for every receiver.
    pub drop_probability: f64,
    /// Probability that a frame is delivered twice, back to back.
    pub duplicate_probability: f64,
    /// Probability that a relayed packet (all its frames) is held back by [`HubNoise::delay`]
    /// (later packets may overtake it: reordering, as a delayed retransmission would cause).
    pub delay_probability: f64,
    /// How long a delayed packet is held.
    pub delay: Duration,
    /// Seed of the generator.
    pub seed: u64,
}

impl HubNoise {
    /// No noise.
    pub const NONE: HubNoise = HubNoise {
        drop_probability: 0.0,
        duplicate_probability: 0.0,
        delay_probability: 0.0,
        delay: Duration::ZERO,
        seed: 0,
    };

    /// Whether any noise is configured.
    pub fn is_none(&self) -> bool {
        self.drop_probability == 0.0
            && self.duplicate_probability == 0.0
            && (self.delay_probability == 0.0 || self.delay.is_zero())
    }

    /// Checks that the probabilities are in `[0, 1]`.
    ///
    /// # Errors
    /// [`CanError::InvalidConfig`] otherwise.
    pub fn validate(&self) -> Result<(), CanError> {
        let p = [
            self.drop_probability,
            self.duplicate_probability,
            self.delay_probability,
        ];
        if p.iter().all(|p| (0.0..=1.0).contains(p)) {
            Ok(())
        } else {
            Err(CanError::InvalidConfig(
                "hub noise probabilities must be in [0, 1]",
            ))
        }
    }
}

impl Default for HubNoise {
    fn default() -> Self {
        Self::NONE
    }
}

/// What the noise did to one packet.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Applied {
    /// Frames dropped.
    pub dropped: u64,
    /// Frames duplicated.
    pub duplicated: u64,
    /// Whether the packet is to be delayed.
    pub delay: bool,
}

/// The hub's noise generator (xorshift64*, plenty for test noise).
#[derive(Clone, Debug)]
pub(crate) struct Noise {
    config: HubNoise,
    state: u64,
}

impl Noise {
    pub(crate) fn new(config: HubNoise) -> Self {
        Self {
            config,
            // Never 0 (xorshift's fixed point).
            state: (config.seed ^ 0x9E37_79B9_7F4A_7C15) | 1,
        }
    }

    /// A uniform sample in `[0, 1)`.
    fn uniform(&mut self) -> f64 {
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        (x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.uniform() < p
    }

    /// The hold time of a delayed packet.
    pub(crate) fn delay(&self) -> Duration {
        self.config.delay
    }

    /// Writes the DATA packet `packet` (already validated) with this noise applied into `out`
    /// (sequence number kept; the hub rewrites it per destination); returns the bytes written
    /// and what was done. A packet whose frames were all dropped has no frames (the caller then
    /// relays nothing).
    pub(crate) fn apply(
        &mut self,
        packet: &cannelloni::Packet<'_>,
        out: &mut [u8],
    ) -> Result<(usize, Applied), CanError> {
        let mut applied = Applied::default();
        let mut b = PacketBuilder::new(out, packet.header().seq)
            .map_err(|_| CanError::InvalidConfig("hub noise buffer too small"))?;
        for frame in packet.frames() {
            if self.chance(self.config.drop_probability) {
                applied.dropped += 1;
                continue;
            }
            let copies = if self.chance(self.config.duplicate_probability) {
                applied.duplicated += 1;
                2
            } else {
                1
            };
            for _ in 0..copies {
                if b.push(&frame).is_err() {
                    // The packet is full (a duplicate that does not fit): the copy is lost.
                    break;
                }
            }
        }
        applied.delay = !self.config.delay.is_zero()
            && b.count() > 0
            && self.chance(self.config.delay_probability);
        Ok((b.finish(), applied))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::CanFrame;

    fn packet(n: usize) -> Vec<u8> {
        let frames: Vec<CanFrame> = (0..n)
            .map(|i| CanFrame::standard(0x180 + i as u16, &[i as u8; 6]).unwrap())
            .collect();
        let mut buf = vec![0u8; 2048];
        let len = cannelloni::encode_packet(7, &frames, &mut buf).unwrap();
        buf.truncate(len);
        buf
    }

    #[test]
    fn no_noise_relays_the_packet_unchanged() {
        let bytes = packet(5);
        let p = cannelloni::decode_packet(&bytes).unwrap();
        let mut out = vec![0u8; 2048];
        let (n, applied) = Noise::new(HubNoise::NONE).apply(&p, &mut out).unwrap();
        assert_eq!(&out[..n], &bytes[..]);
        assert_eq!(applied, Applied::default());
        assert!(HubNoise::NONE.is_none());
    }

    #[test]
    fn loss_and_duplication_rates_match_the_configuration() {
        let bytes = packet(10);
        let p = cannelloni::decode_packet(&bytes).unwrap();
        let mut noise = Noise::new(HubNoise {
            drop_probability: 0.1,
            duplicate_probability: 0.05,
            delay_probability: 0.2,
            delay: Duration::from_millis(1),
            seed: 3,
        });
        let mut out = vec![0u8; 4096];
        let (mut dropped, mut duplicated, mut delayed, mut frames) = (0, 0, 0, 0);
        for _ in 0..2000 {
            let (n, a) = noise.apply(&p, &mut out).unwrap();
            let q = cannelloni::decode_packet(&out[..n]).unwrap();
            assert_eq!(u64::from(q.header().count), 10 - a.dropped + a.duplicated);
            frames += 10;
            dropped += a.dropped;
            duplicated += a.duplicated;
            delayed += u64::from(a.delay);
        }
        let rate = |n: u64, of: u64| n as f64 / of as f64;
        assert!((rate(dropped, frames) - 0.1).abs() < 0.02, "{dropped}");
        // Duplication is drawn for the frames kept.
        assert!(
            (rate(duplicated, frames - dropped) - 0.05).abs() < 0.015,
            "{duplicated}"
        );
        assert!((rate(delayed, 2000) - 0.2).abs() < 0.04, "{delayed}");
    }

    #[test]
    fn probabilities_outside_0_1_are_refused() {
        let bad = HubNoise {
            drop_probability: 1.5,
            ..HubNoise::NONE
        };
        assert!(bad.validate().is_err());
        assert!(HubNoise::NONE.validate().is_ok());
    }
}
