//! Round-trip measurement between two processes: one sends [`ActionChunk`]s on
//! `vca/{robot}/diag/ping`, the other ([`serve_pong`]) sends each back on `.../diag/pong`. Both
//! directions go through the full typed path (validate, encode, zenoh, envelope check, decode,
//! validate) with the control QoS that real chunks use.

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

/// Answers every ping with the same message until the session closes or `stop` resolves;
/// returns how many it answered. Rejected pings are logged and skipped.
pub async fn serve_pong(bus: &Bus, stop: impl Future<Output = ()>) -> Result<u64, BusError> {
    let sub = bus.subscriber(topics::diag_ping(bus.keys())).await?;
    let publisher = bus.publisher(topics::diag_pong(bus.keys())).await?;
    let mut answered = 0u64;
    tokio::pin!(stop);
    loop {
        tokio::select! {
            _ = &mut stop => return Ok(answered),
            r = sub.recv() => match r {
                Ok(received) => {
                    publisher.put(&received.msg).await?;
                    answered += 1;
                }
                Err(BusError::Closed) => return Ok(answered),
                Err(e) => tracing::warn!(%e, "ignoring a ping"),
            }
        }
    }
}

/// Sends `rounds` pings of `msg` one at a time (after `warmup` unmeasured ones), each after the
/// previous reply, and measures each round trip. Waits up to `connect_timeout` for the answering
/// process; each reply may take up to `reply_timeout`.
pub async fn ping(
    bus: &Bus,
    mut msg: ActionChunk,
    rounds: u64,
    warmup: u64,
    connect_timeout: Duration,
    reply_timeout: Duration,
) -> Result<RoundTrips, PingError> {
    let publisher = bus.publisher(topics::diag_ping(bus.keys())).await?;
    let sub = bus.subscriber(topics::diag_pong(bus.keys())).await?;
    let message_bytes = vca_protocol::encode(&msg).map_err(BusError::from)?.len();

    // Until the pong side is linked and its reply publisher matched, pings may be lost: resend
    // a probe until one comes back.
    let deadline = Instant::now() + connect_timeout;
    msg.seq = u64::MAX;
    loop {
        if Instant::now() > deadline {
            return Err(PingError::NoPeer(connect_timeout, bus.keys().diag_ping()));
        }
        publisher.put(&msg).await?;
        match tokio::time::timeout(Duration::from_millis(100), sub.recv()).await {
            Ok(Ok(r)) if r.msg.seq == u64::MAX => break,
            Ok(Err(e)) => return Err(e.into()),
            _ => continue,
        }
    }

    let mut samples_us = Vec::with_capacity(rounds as usize);
    for round in 0..warmup + rounds {
        msg.seq = round;
        msg.header.stamp = Time::now();
        let start = Instant::now();
        publisher.put(&msg).await?;
        let reply = loop {
            match tokio::time::timeout(reply_timeout, sub.recv()).await {
                Err(_) => {
                    return Err(PingError::Timeout {
                        round,
                        timeout: reply_timeout,
                    });
                }
                Ok(Err(e)) => return Err(e.into()),
                // Late replies to the probes: skip.
                Ok(Ok(r)) if r.msg.seq != round => continue,
                Ok(Ok(r)) => break r.msg,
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
