//! CAN noise a [`UdpHub`](super::UdpHub) can add to what it relays (soak and fault tests):
//! frames lost, frames duplicated, packets delayed ([`HubNoise`]), and corruption
//! ([`HubCorruption`]). Decided per frame (loss, duplication, bit errors) or per relayed packet
//! (delay, damaged datagrams), the same for every receiver (on a real bus a lost frame is lost
//! for all), from a seeded generator, so a run is repeatable for a given arrival order.
//!
//! Corruption comes in the two forms a bus over UDP can meet:
//! - **bit errors on the CAN wire** (flipped payload bits of a data frame): the 15-bit CRC of
//!   every CAN frame detects them (any burst up to 15 bits, any 5 flipped bits), so a CRC-checked
//!   bus never delivers the damaged frame: the hub drops it for every receiver and counts it in
//!   [`HubStats::crc_errors`](super::HubStats::crc_errors), the error counter a controller would
//!   raise. (A controller in its default mode would also retransmit it after the error frame;
//!   the hub models the worse case of one-shot transmission, so the frame is lost.)
//! - **a damaged UDP datagram** (cannelloni framing broken: truncated inside a frame, a wrong
//!   version byte or a frame count that does not match the bytes): every receiver's cannelloni
//!   parser must reject it, and counts it (`UdpStats::malformed_packets`); its frames are lost.
//!
//! This is the cross-process counterpart of the in-process [`FaultConfig`](super::FaultConfig)
//! of the [`VirtualBus`](super::VirtualBus).

use std::time::Duration;

use super::cannelloni::{self, HEADER_LEN, PacketBuilder};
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

/// Corruption added by a hub (none by default). Probabilities in `[0, 1]`; see the
/// [module docs](self) for what each models.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HubCorruption {
    /// Probability that a data frame has payload bits flipped on the wire: caught by the CAN
    /// CRC, dropped for every receiver and counted as a CRC error.
    pub crc_error_probability: f64,
    /// Probability that a relayed datagram (all its frames) arrives damaged, so that the
    /// receivers' cannelloni parser rejects it.
    pub damaged_datagram_probability: f64,
}

impl HubCorruption {
    /// No corruption.
    pub const NONE: HubCorruption = HubCorruption {
        crc_error_probability: 0.0,
        damaged_datagram_probability: 0.0,
    };

    /// Whether any corruption is configured.
    pub fn is_none(&self) -> bool {
        self.crc_error_probability == 0.0 && self.damaged_datagram_probability == 0.0
    }

    /// Checks that the probabilities are in `[0, 1]`.
    ///
    /// # Errors
    /// [`CanError::InvalidConfig`] otherwise.
    pub fn validate(&self) -> Result<(), CanError> {
        let p = [
            self.crc_error_probability,
            self.damaged_datagram_probability,
        ];
        if p.iter().all(|p| (0.0..=1.0).contains(p)) {
            Ok(())
        } else {
            Err(CanError::InvalidConfig(
                "hub corruption probabilities must be in [0, 1]",
            ))
        }
    }
}

impl Default for HubCorruption {
    fn default() -> Self {
        Self::NONE
    }
}

/// What the noise did to one packet.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Applied {
    /// Frames dropped.
    pub dropped: u64,
    /// Data frames dropped as CRC errors (corrupted on the wire).
    pub crc_errors: u64,
    /// Frames duplicated.
    pub duplicated: u64,
    /// Whether the packet is to be delayed.
    pub delay: bool,
}

/// The hub's noise generator (xorshift64*, plenty for test noise).
#[derive(Clone, Debug)]
pub(crate) struct Noise {
    config: HubNoise,
    corruption: HubCorruption,
    state: u64,
}

impl Noise {
    pub(crate) fn new(config: HubNoise, corruption: HubCorruption) -> Self {
        Self {
            config,
            corruption,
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
            let data = !frame.is_error_frame() && !frame.is_remote();
            if data && self.chance(self.corruption.crc_error_probability) {
                applied.crc_errors += 1;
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

    /// Whether to damage the next relayed datagram ([`HubCorruption::damaged_datagram_probability`]).
    pub(crate) fn damage_next(&mut self) -> bool {
        self.chance(self.corruption.damaged_datagram_probability)
    }

    /// Damages the well-formed DATA packet `packet[..len]` (at least one frame) in place so that
    /// a cannelloni parser must reject it; returns its new length. One of: cut inside its last
    /// frame, an unknown version byte, a frame count one higher than the frames present.
    pub(crate) fn damage(&mut self, packet: &mut [u8], len: usize) -> usize {
        match (self.uniform() * 3.0) as u32 {
            0 if len > HEADER_LEN => {
                // Cut 1..=4 bytes (never into the header): the last frame is incomplete.
                let cut = 1 + (self.uniform() * 4.0) as usize;
                len - cut.min(len - HEADER_LEN)
            }
            1 => {
                packet[0] ^= 0x80;
                len
            }
            _ => {
                // The count (big-endian u16 at bytes 3..5) one higher: a frame is missing.
                let count = u16::from_be_bytes([packet[3], packet[4]]).wrapping_add(1);
                packet[3..5].copy_from_slice(&count.to_be_bytes());
                len
            }
        }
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
        let (n, applied) = Noise::new(HubNoise::NONE, HubCorruption::NONE)
            .apply(&p, &mut out)
            .unwrap();
        assert_eq!(&out[..n], &bytes[..]);
        assert_eq!(applied, Applied::default());
        assert!(HubNoise::NONE.is_none());
    }

    #[test]
    fn loss_and_duplication_rates_match_the_configuration() {
        let bytes = packet(10);
        let p = cannelloni::decode_packet(&bytes).unwrap();
        let mut noise = Noise::new(
            HubNoise {
                drop_probability: 0.1,
                duplicate_probability: 0.05,
                delay_probability: 0.2,
                delay: Duration::from_millis(1),
                seed: 3,
            },
            HubCorruption::NONE,
        );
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
        let bad = HubCorruption {
            damaged_datagram_probability: -0.1,
            ..HubCorruption::NONE
        };
        assert!(bad.validate().is_err());
        assert!(HubCorruption::NONE.validate().is_ok());
        assert!(HubCorruption::NONE.is_none());
    }

    #[test]
    fn crc_errors_drop_data_frames_only_at_the_configured_rate() {
        let mut frames: Vec<CanFrame> = (0..9)
            .map(|i| CanFrame::standard(0x180 + i as u16, &[0x55; 8]).unwrap())
            .collect();
        frames.push(crate::can::ErrorFrame::BUS_OFF.to_frame());
        let mut bytes = vec![0u8; 2048];
        let len = cannelloni::encode_packet(1, &frames, &mut bytes).unwrap();
        let p = cannelloni::decode_packet(&bytes[..len]).unwrap();
        let corruption = HubCorruption {
            crc_error_probability: 0.2,
            ..HubCorruption::NONE
        };
        let mut noise = Noise::new(HubNoise::NONE, corruption);
        let mut out = vec![0u8; 4096];
        let (mut crc, mut error_frames) = (0, 0);
        for _ in 0..2000 {
            let (n, a) = noise.apply(&p, &mut out).unwrap();
            let q = cannelloni::decode_packet(&out[..n]).unwrap();
            assert_eq!(u64::from(q.header().count), 10 - a.crc_errors);
            // What is delivered is intact (the CRC never lets a damaged frame through).
            for f in q.frames() {
                assert!(frames.contains(&f), "{f:?}");
                error_frames += u64::from(f.is_error_frame());
            }
            crc += a.crc_errors;
        }
        assert_eq!(
            error_frames, 2000,
            "error frames carry no CRC-checked payload here"
        );
        let rate = crc as f64 / (9.0 * 2000.0);
        assert!((rate - 0.2).abs() < 0.02, "{rate}");
    }

    #[test]
    fn a_damaged_datagram_is_always_rejected_by_the_parser() {
        let corruption = HubCorruption {
            damaged_datagram_probability: 0.5,
            ..HubCorruption::NONE
        };
        let mut noise = Noise::new(HubNoise::NONE, corruption);
        let (mut damaged, mut kinds) = (0, std::collections::BTreeSet::new());
        for n in 1..=40 {
            let bytes = packet(1 + n % 7);
            if !noise.damage_next() {
                continue;
            }
            damaged += 1;
            let mut b = bytes.clone();
            let len = noise.damage(&mut b, bytes.len());
            let err = cannelloni::decode_packet(&b[..len]).expect_err("damaged but accepted");
            kinds.insert(format!("{err:?}").split('(').next().unwrap().to_owned());
        }
        assert!(damaged > 10, "{damaged}");
        assert!(kinds.len() >= 2, "{kinds:?}");
    }
}
