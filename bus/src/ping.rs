//! Round-trip measurement between two processes: one sends [`ActionChunk`]s on
//! `vca/{robot}/diag/ping`, the other ([`serve_pong`]) sends each back on `.../diag/pong`. Both
//! directions go through the full typed path (validate, encode, zenoh, envelope check, decode,
//! validate) with the control QoS that real chunks use.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vca_protocol::msg::{ActionChunk, Time};

use crate::error::BusError;
use crate::session::Bus;
use crate::topic::topics;

/// Round-trip times of one run, µs, sorted ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundTrips {
    /// One entry per measured round, µs, ascending.
    pub samples_us: Vec<f64>,
    /// Encoded size of the message sent each way, bytes.
    pub message_bytes: usize,
}

impl RoundTrips {
    /// The `p`-th percentile (0..=100, nearest rank), µs.
    pub fn percentile(&self, p: f64) -> f64 {
        if self.samples_us.is_empty() {
            return f64::NAN;
        }
        let rank = ((p / 100.0) * self.samples_us.len() as f64).ceil() as usize;
        self.samples_us[rank.clamp(1, self.samples_us.len()) - 1]
    }

    /// The figures as `name value unit` lines, `name` prefixing each.
    pub fn figures(&self, name: &str) -> String {
        let n = self.samples_us.len();
        let mean = self.samples_us.iter().sum::<f64>() / n.max(1) as f64;
        format!(
            "{name}_rounds {n} count\n{name}_message {} B\n{name}_p50 {:.1} us\n\
             {name}_p99 {:.1} us\n{name}_max {:.1} us\n{name}_mean {:.1} us\n",
            self.message_bytes,
            self.percentile(50.0),
            self.percentile(99.0),
            self.percentile(100.0),
            mean,
        )
    }
}

/// Why a ping run failed.
#[derive(Debug, thiserror::Error)]
pub enum PingError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// No answering process was found in time.
    #[error("no vca-ping --pong answered on {key} within {0:?}", key = .1)]
    NoPeer(Duration, String),
    /// A reply did not come back in time.
    #[error("round {round}: no reply within {timeout:?}")]
    Timeout {
        /// The round.
        round: u64,
        /// How long it waited.
        timeout: Duration,
    },
    /// A reply differed from what was sent.
    #[error("round {0}: the reply differs from the request")]
    Corrupted(u64),
}

/// Answers every ping with the same message until the session closes or `stop` is set; returns
/// how many it answered. Rejected pings are logged and skipped. Blocking: run it on a thread of
/// its own (it waits in zenoh's channel rather than hopping through an async runtime, which
/// would add two thread wake-ups to every round trip).
pub fn serve_pong(bus: &Bus, stop: &AtomicBool) -> Result<u64, BusError> {
    let sub = bus.subscriber(topics::diag_ping(bus.keys()))?;
    let publisher = bus.publisher(topics::diag_pong(bus.keys()))?;
    let mut answered = 0u64;
    while !stop.load(Ordering::Relaxed) {
        match sub.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(received)) => {
                publisher.put_blocking(&received.msg)?;
                answered += 1;
            }
            Ok(None) => {}
            Err(BusError::Closed) => break,
            Err(e) => tracing::warn!(%e, "ignoring a ping"),
        }
    }
    Ok(answered)
}

/// Sends `rounds` pings of `msg` one at a time (after `warmup` unmeasured ones), each after the
/// previous reply, and measures each round trip. Waits up to `connect_timeout` for the answering
/// process; each reply may take up to `reply_timeout`. Blocking, like [`serve_pong`].
pub fn ping(
    bus: &Bus,
    mut msg: ActionChunk,
    rounds: u64,
    warmup: u64,
    connect_timeout: Duration,
    reply_timeout: Duration,
) -> Result<RoundTrips, PingError> {
    let publisher = bus.publisher(topics::diag_ping(bus.keys()))?;
    let sub = bus.subscriber(topics::diag_pong(bus.keys()))?;
    let message_bytes = vca_protocol::encode(&msg).map_err(BusError::from)?.len();

    // Until the pong side is linked and its reply publisher matched, pings may be lost: resend
    // a probe until one comes back.
    let deadline = Instant::now() + connect_timeout;
    msg.seq = u64::MAX;
    loop {
        if Instant::now() > deadline {
            return Err(PingError::NoPeer(connect_timeout, bus.keys().diag_ping()));
        }
        publisher.put_blocking(&msg)?;
        if let Some(r) = sub.recv_timeout(Duration::from_millis(100))? {
            if r.msg.seq == u64::MAX {
                break;
            }
        }
    }

    let mut samples_us = Vec::with_capacity(rounds as usize);
    for round in 0..warmup + rounds {
        msg.seq = round;
        msg.header.stamp = Time::now();
        let start = Instant::now();
        publisher.put_blocking(&msg)?;
        let reply = loop {
            match sub.recv_timeout(reply_timeout)? {
                None => {
                    return Err(PingError::Timeout {
                        round,
                        timeout: reply_timeout,
                    });
                }
                // Late replies to the probes: skip.
                Some(r) if r.msg.seq != round => continue,
                Some(r) => break r.msg,
            }
        };
        let elapsed = start.elapsed();
        if reply != msg {
            return Err(PingError::Corrupted(round));
        }
        if round >= warmup {
            samples_us.push(elapsed.as_secs_f64() * 1e6);
        }
    }
    samples_us.sort_by(f64::total_cmp);
    Ok(RoundTrips {
        samples_us,
        message_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let r = RoundTrips {
            samples_us: (1..=100).map(f64::from).collect(),
            message_bytes: 0,
        };
        assert_eq!(r.percentile(50.0), 50.0);
        assert_eq!(r.percentile(99.0), 99.0);
        assert_eq!(r.percentile(100.0), 100.0);
        assert_eq!(r.percentile(0.0), 1.0);
        assert!(r.figures("x").contains("x_p99 99.0 us\n"));
    }
}
