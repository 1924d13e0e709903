//! NMT (network management, CiA 301): commands from the master on COB-ID 0x000, and the node
//! states that heartbeats (COB-ID `0x700 + node`) report.

use std::fmt;

use super::{NodeId, cob};
use crate::can::CanFrame;

/// An NMT command (first byte of a COB-ID 0x000 frame; the second is the node id, 0 = all).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NmtCommand {
    /// Start remote node: to operational (PDOs run).
    Start,
    /// Stop remote node: to stopped (only NMT and heartbeat).
    Stop,
    /// Enter pre-operational (SDO, no PDO).
    EnterPreOperational,
    /// Reset node: application and communication parameters to power-on values.
    ResetNode,
    /// Reset communication: communication parameters (0x1000..0x1FFF) to power-on values.
    ResetCommunication,
}

impl NmtCommand {
    /// The command specifier byte.
    pub const fn specifier(self) -> u8 {
        match self {
            Self::Start => 0x01,
            Self::Stop => 0x02,
            Self::EnterPreOperational => 0x80,
            Self::ResetNode => 0x81,
            Self::ResetCommunication => 0x82,
        }
    }

    /// From the specifier byte.
    pub const fn from_specifier(cs: u8) -> Option<Self> {
        Some(match cs {
            0x01 => Self::Start,
            0x02 => Self::Stop,
            0x80 => Self::EnterPreOperational,
            0x81 => Self::ResetNode,
            0x82 => Self::ResetCommunication,
            _ => return None,
        })
    }

    /// The NMT frame addressed to `node` (`None`: every node).
    pub fn to_frame(self, node: Option<NodeId>) -> CanFrame {
        CanFrame::standard(cob::NMT, &[self.specifier(), node.map_or(0, NodeId::get)])
            .unwrap_or_else(|_| unreachable!("NMT frames are 2 bytes on id 0"))
    }

    /// Decodes an NMT frame's payload into (command, addressed node id; 0 = all).
    pub fn decode(data: &[u8]) -> Option<(Self, u8)> {
        match data {
            [cs, node] => Some((Self::from_specifier(*cs)?, *node)),
            _ => None,
        }
    }
}

/// A node's NMT state as its heartbeat reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// The boot-up message (sent once after initialisation).
    BootUp,
    /// Stopped.
    Stopped,
    /// Operational.
    Operational,
    /// Pre-operational.
    PreOperational,
}

impl NmtState {
    /// The heartbeat byte.
    pub const fn code(self) -> u8 {
        match self {
            Self::BootUp => 0x00,
            Self::Stopped => 0x04,
            Self::Operational => 0x05,
            Self::PreOperational => 0x7F,
        }
    }

    /// From the heartbeat byte (bit 7, the toggle of node guarding, is ignored).
    pub const fn from_code(code: u8) -> Option<Self> {
        Some(match code & 0x7F {
            0x00 => Self::BootUp,
            0x04 => Self::Stopped,
            0x05 => Self::Operational,
            0x7F => Self::PreOperational,
            _ => return None,
        })
    }

    /// The heartbeat frame of `node` in this state.
    pub fn heartbeat_frame(self, node: NodeId) -> CanFrame {
        CanFrame::standard(cob::HEARTBEAT + u16::from(node.get()), &[self.code()])
            .unwrap_or_else(|_| unreachable!("heartbeat ids are 11-bit"))
    }
}

impl fmt::Display for NmtState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::BootUp => "boot-up",
            Self::Stopped => "stopped",
            Self::Operational => "operational",
            Self::PreOperational => "pre-operational",
        })
    }
}

/// Heartbeat consumer for one node: the node is *lost* when no heartbeat arrived for longer than
/// the timeout. O(1), no allocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HeartbeatConsumer {
    /// Timeout, ns; 0 disables the check.
    timeout_ns: u64,
    /// When the last heartbeat arrived (or monitoring started), ns.
    last_ns: u64,
    /// State it reported.
    last_state: Option<NmtState>,
    /// Monitoring is on (starts at the first heartbeat or [`HeartbeatConsumer::arm`]).
    armed: bool,
}

impl HeartbeatConsumer {
    /// A consumer with `timeout_ns` (0: never times out), not yet armed.
    pub const fn new(timeout_ns: u64) -> Self {
        Self {
            timeout_ns,
            last_ns: 0,
            last_state: None,
            armed: false,
        }
    }

    /// Starts monitoring at `now_ns` as if a heartbeat had just arrived.
    pub fn arm(&mut self, now_ns: u64) {
        self.armed = true;
        self.last_ns = now_ns;
    }

    /// Stops monitoring.
    pub fn disarm(&mut self) {
        self.armed = false;
    }

    /// Records a heartbeat received at `at_ns`.
    pub fn on_heartbeat(&mut self, state: NmtState, at_ns: u64) {
        self.last_state = Some(state);
        self.last_ns = self.last_ns.max(at_ns);
        self.armed = true;
    }

    /// The state last reported.
    pub fn last_state(&self) -> Option<NmtState> {
        self.last_state
    }

    /// When the last heartbeat arrived, ns.
    pub fn last_ns(&self) -> u64 {
        self.last_ns
    }

    /// `true` when monitoring and more than the timeout passed since the last heartbeat.
    pub fn is_lost(&self, now_ns: u64) -> bool {
        self.armed && self.timeout_ns > 0 && now_ns.saturating_sub(self.last_ns) > self.timeout_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nmt_bytes() {
        let n = NodeId::new(3).unwrap();
        let f = NmtCommand::ResetCommunication.to_frame(Some(n));
        assert_eq!((f.id().as_raw(), f.data()), (0, &[0x82, 3][..]));
        for c in [
            NmtCommand::Start,
            NmtCommand::Stop,
            NmtCommand::EnterPreOperational,
            NmtCommand::ResetNode,
            NmtCommand::ResetCommunication,
        ] {
            assert_eq!(NmtCommand::decode(c.to_frame(None).data()), Some((c, 0)));
        }
        assert_eq!(NmtCommand::decode(&[0x03, 0]), None);
        let h = NmtState::Operational.heartbeat_frame(n);
        assert_eq!((h.id().as_raw(), h.data()), (0x703, &[0x05][..]));
        assert_eq!(NmtState::from_code(0x85), Some(NmtState::Operational));
    }

    #[test]
    fn heartbeat_timeout() {
        let mut c = HeartbeatConsumer::new(100);
        assert!(!c.is_lost(1_000));
        c.on_heartbeat(NmtState::Operational, 1_000);
        assert!(!c.is_lost(1_100));
        assert!(c.is_lost(1_101));
        c.on_heartbeat(NmtState::Operational, 1_101);
        assert!(!c.is_lost(1_150));
    }
}
