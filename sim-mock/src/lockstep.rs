//! Run a master and simulated drives in one thread, in simulated time.
//!
//! [`Lockstep`] is the master's [`CanTransport`]: it wraps the master's endpoint of a
//! [`VirtualBus`](vca_hw_drivers::can::VirtualBus) on a [`ManualClock`] and, whenever the
//! master looks for frames, polls the [`SimBus`] first; when the master waits (`recv` with a
//! timeout) it moves simulated time forward in steps of `tick_ns`, polling the drives at each
//! step, until a frame arrives or the timeout is spent. The master's code is exactly the code
//! that runs on hardware; ten simulated seconds take well under a second of real time.

use std::sync::Arc;
use std::time::Duration;

use vca_hw_drivers::can::{
    BusState, CanError, CanFrame, CanTransport, Clock, ManualClock, Received,
};

use crate::drives::SimBus;

/// A master endpoint with simulated drives behind it (see the [module docs](self)).
#[derive(Debug)]
pub struct Lockstep<M: CanTransport, S: CanTransport> {
    master: M,
    sims: SimBus<S>,
    clock: Arc<ManualClock>,
    tick_ns: u64,
}

impl<M: CanTransport, S: CanTransport> Lockstep<M, S> {
    /// Wraps `master` (an endpoint on a bus whose clock is `clock`) with `sims`; simulated
    /// time moves in steps of `tick_ns` (>= 1) while the master waits.
    pub fn new(master: M, sims: SimBus<S>, clock: Arc<ManualClock>, tick_ns: u64) -> Self {
        Self {
            master,
            sims,
            clock,
            tick_ns: tick_ns.max(1),
        }
    }

    /// The simulated drives.
    pub fn sims(&self) -> &SimBus<S> {
        &self.sims
    }

    /// The simulated drives, mutably (fault injection).
    pub fn sims_mut(&mut self) -> &mut SimBus<S> {
        &mut self.sims
    }

    /// The clock.
    pub fn clock(&self) -> &Arc<ManualClock> {
        &self.clock
    }

    /// Lets simulated time pass until `t_ns`, the drives running (frames for the master stay
    /// queued for it).
    ///
    /// # Errors
    /// A receive error of the drives' endpoints.
    pub fn idle_until(&mut self, t_ns: u64) -> Result<(), CanError> {
        loop {
            self.sims.poll()?;
            let now = self.clock.now_ns();
            if now >= t_ns {
                return Ok(());
            }
            self.clock.advance_to((now + self.tick_ns).min(t_ns));
        }
    }
}

impl<M: CanTransport, S: CanTransport> CanTransport for Lockstep<M, S> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.master.send(frame)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, CanError> {
        let deadline = self
            .clock
            .now_ns()
            .saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
        loop {
            self.sims.poll()?;
            if let Some(r) = self.master.try_recv()? {
                return Ok(Some(r));
            }
            let now = self.clock.now_ns();
            if now >= deadline {
                return Ok(None);
            }
            self.clock.advance_to((now + self.tick_ns).min(deadline));
        }
    }

    fn try_recv(&mut self) -> Result<Option<Received>, CanError> {
        self.sims.poll()?;
        self.master.try_recv()
    }

    fn bus_state(&self) -> BusState {
        self.master.bus_state()
    }
}
