//! The hand-off between the servo thread and the non-real-time bus side: bounded
//! `std::sync::mpsc::sync_channel`s used with `try_send` / `try_recv` only, and a lock-free
//! "ml-worker alive" stamp.
//!
//! The channels' arrays are allocated once, by [`handoff`]; no lock is taken while nobody
//! waits, and neither side waits (the bus side polls). Chunks arrive boxed and go back the same
//! way to be freed on the bus side, so the servo thread neither allocates nor frees.
//!
//! **One clock**: the hand-off carries the clock the servo cycle reads its time from
//! ([`Handoff::now_ns`]: watchdogs, teleoperation sample age) and the bus side stamps the
//! ml-worker's signs of life with ([`WorkerAlive::mark`]), so the two always compare. Tests
//! drive time by handing in a manual clock.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};

use vca_hw_drivers::can::Clock;
use vca_protocol::msg::{ActionChunk, CommandKind};

use crate::snapshot::ServoSnapshot;

/// Chunks in flight to the servo thread.
const CHUNKS_IN: usize = 16;
/// Chunks in flight back to be freed: twice the inbound queue, so that it is never full while
/// the bus side drains it.
const CHUNKS_BACK: usize = 32;
/// Operator commands in flight.
const COMMANDS_IN: usize = 32;
/// Snapshots in flight to the bus side.
const SNAPSHOTS_OUT: usize = 256;

/// The servo thread's ends of the hand-off.
#[derive(Debug)]
pub struct Handoff {
    /// Chunks from the bus side.
    pub chunks_in: Receiver<Box<ActionChunk>>,
    /// Chunks back to the bus side, to be freed there.
    pub chunks_back: SyncSender<Box<ActionChunk>>,
    /// Operator commands from the bus side.
    pub commands_in: Receiver<CommandKind>,
    /// Snapshots to the bus side.
    pub snapshots_out: SyncSender<ServoSnapshot>,
    /// The ml-worker's last sign of life, on the hand-off's clock.
    pub worker: WorkerAlive,
}

impl Handoff {
    /// Now on the hand-off's clock, ns (at least 1): the servo cycle's time base. Real-time
    /// safe.
    pub fn now_ns(&self) -> u64 {
        self.worker.now_ns()
    }
}

/// A lock-free "ml-worker alive" signal: the bus side [`WorkerAlive::mark`]s every worker
/// health report, the servo thread [`WorkerAlive::last_ns`] reads the time of the newest one.
/// Both read the hand-off's clock (ns, at least 1; 0 in the stamp: never marked).
#[derive(Debug, Clone)]
pub struct WorkerAlive {
    clock: Arc<dyn Clock>,
    last: Arc<AtomicU64>,
}

impl WorkerAlive {
    /// Now on the hand-off's clock, ns (at least 1). Real-time safe.
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns().max(1)
    }

    /// The ml-worker was heard from now.
    pub fn mark(&self) {
        self.last.store(self.now_ns(), Ordering::Release);
    }

    /// When the ml-worker was last heard from (`None`: never). Real-time safe.
    pub fn last_ns(&self) -> Option<u64> {
        match self.last.load(Ordering::Acquire) {
            0 => None,
            t => Some(t),
        }
    }
}

/// The bus side's ends of a [`Handoff`].
#[derive(Debug)]
pub struct BusEnds {
    /// Send chunks here (`try_send`: when full, the chunk is dropped and counted there).
    pub chunks: SyncSender<Box<ActionChunk>>,
    /// Chunks coming back, to free.
    pub chunks_back: Receiver<Box<ActionChunk>>,
    /// Send operator commands here.
    pub commands: SyncSender<CommandKind>,
    /// Snapshots from the servo thread.
    pub snapshots: Receiver<ServoSnapshot>,
    /// Mark every ml-worker health report here.
    pub worker: WorkerAlive,
}

/// Both ends of the hand-off channels (allocated here, once), on `clock` (the servo cycle's
/// time base; use the masters' clock).
pub fn handoff(clock: Arc<dyn Clock>) -> (Handoff, BusEnds) {
    let (chunks, chunks_in) = std::sync::mpsc::sync_channel(CHUNKS_IN);
    let (chunks_back, back_rx) = std::sync::mpsc::sync_channel(CHUNKS_BACK);
    let (commands, commands_in) = std::sync::mpsc::sync_channel(COMMANDS_IN);
    let (snapshots_out, snapshots) = std::sync::mpsc::sync_channel(SNAPSHOTS_OUT);
    let worker = WorkerAlive {
        clock,
        last: Arc::new(AtomicU64::new(0)),
    };
    (
        Handoff {
            chunks_in,
            chunks_back,
            commands_in,
            snapshots_out,
            worker: worker.clone(),
        },
        BusEnds {
            chunks,
            chunks_back: back_rx,
            commands,
            snapshots,
            worker,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;
    use vca_hw_drivers::can::ManualClock;

    #[test]
    fn the_worker_stamp_is_on_the_handoffs_clock() {
        let clock = Arc::new(ManualClock::new(0));
        let (servo, bus) = handoff(clock.clone());
        assert_eq!(servo.worker.last_ns(), None);
        assert_eq!(servo.now_ns(), 1, "never 0 (0 means never marked)");
        clock.advance(Duration::from_millis(5));
        bus.worker.mark();
        assert_eq!(servo.worker.last_ns(), Some(5_000_000));
        assert_eq!(servo.now_ns(), 5_000_000);
    }
}
