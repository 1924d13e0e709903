//! Shared rig: one virtual bus on a manual clock, seven simulated drives (six joints and a
//! gripper, node ids 1..=7, each on its own endpoint), a master in lock-step with them, and a
//! monitor endpoint that sees every frame.

#![allow(dead_code, unreachable_pub)]

use std::sync::Arc;

use vca_hw_drivers::can::{
    CanTransport, Clock, EndpointConfig, FaultConfig, ManualClock, VirtualBus, VirtualBusConfig,
    VirtualEndpoint,
};
use vca_hw_drivers::canopen::pdo;
use vca_hw_drivers::canopen::{
    AxisKind, BusMaster, GripperScale, JointScale, MasterConfig, NodeId,
};
use vca_sim_mock::{Lockstep, SimBus, SimDrive, SimDriveConfig};

pub type Master = BusMaster<Lockstep<VirtualEndpoint, VirtualEndpoint>>;

pub const PERIOD_NS: u64 = 4_000_000;
/// Feedback deadline within a cycle.
pub const DEADLINE_NS: u64 = 3_500_000;
pub const TICK_NS: u64 = 50_000;
pub const GRIPPER_NODE: u8 = 7;

pub fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

/// Joints: 4096 counts/rev behind 100:1, alternating sign, an offset; gripper 0..=10,000.
pub fn axis_kinds(nodes: &[u8]) -> Vec<(NodeId, AxisKind)> {
    nodes
        .iter()
        .map(|&n| {
            let kind = if n == GRIPPER_NODE {
                AxisKind::Gripper(GripperScale::new(0, 10_000).unwrap())
            } else {
                AxisKind::Joint(
                    JointScale::new(4096, 100.0, n % 2 == 0, 0.1 * f64::from(n)).unwrap(),
                )
            };
            (node(n), kind)
        })
        .collect()
}

pub fn sim_drives(nodes: &[u8]) -> Vec<SimDrive> {
    nodes
        .iter()
        .map(|&n| {
            let c = if n == GRIPPER_NODE {
                SimDriveConfig::gripper(node(n))
            } else {
                SimDriveConfig::joint(node(n), 1_000.0 * f64::from(n) - 3_000.0)
            };
            SimDrive::new(c)
        })
        .collect()
}

pub struct Rig {
    pub master: Master,
    pub bus: VirtualBus,
    pub clock: Arc<ManualClock>,
    pub monitor: VirtualEndpoint,
    pub nodes: Vec<u8>,
}

pub fn rig_with(nodes: &[u8], sim_nodes: &[u8], config: MasterConfig, seed: u64) -> Rig {
    let clock = Arc::new(ManualClock::new(0));
    let bus = VirtualBus::with_clock(
        VirtualBusConfig {
            seed,
            ..Default::default()
        },
        clock.clone(),
    )
    .unwrap();
    let master_ep = bus.attach();
    let monitor = bus
        .attach_with(EndpointConfig {
            rx_capacity: 8192,
            ..Default::default()
        })
        .unwrap();
    let ports = sim_nodes.iter().map(|_| bus.attach()).collect();
    let sims = SimBus::new(clock.clone(), sim_drives(sim_nodes), ports);
    let lock = Lockstep::new(master_ep, sims, clock.clone(), TICK_NS);
    let master = BusMaster::new(lock, clock.clone(), config, &axis_kinds(nodes)).unwrap();
    Rig {
        master,
        bus,
        clock,
        monitor,
        nodes: nodes.to_vec(),
    }
}

pub fn rig(config: MasterConfig) -> Rig {
    let nodes: Vec<u8> = (1..=7).collect();
    rig_with(&nodes, &nodes, config, 7)
}

impl Rig {
    pub fn now(&self) -> u64 {
        self.clock.now_ns()
    }

    pub fn start(&mut self) {
        self.master
            .run_startup(std::time::Duration::from_secs(5))
            .expect("start-up");
    }

    /// Drains the monitor: RPDO1 frames as (arrival ns, node, controlword, target counts).
    pub fn rpdos(&mut self) -> Vec<(u64, u8, u16, i32)> {
        let mut v = Vec::new();
        while let Some(r) = self.monitor.try_recv().unwrap() {
            let id = r.frame.id().as_raw() as u16;
            if (0x201..=0x27F).contains(&id) {
                let (cw, t) = pdo::decode_rpdo1(r.frame.data()).expect("RPDO1 layout");
                v.push((r.timestamp_ns, (id - 0x200) as u8, cw, t));
            }
        }
        v
    }

    pub fn set_faults(&self, faults: FaultConfig) {
        self.bus.set_faults(faults).unwrap();
    }
}

/// The commanded position of axis `i` at cycle `k`: joints swing +-0.3 rad at 0.5 Hz around
/// `base`, the gripper opens and closes.
pub fn target(i: usize, k: u64, base: f64, is_gripper: bool) -> f64 {
    let t = k as f64 * PERIOD_NS as f64 * 1e-9;
    let s = (std::f64::consts::TAU * 0.5 * t + i as f64).sin();
    if is_gripper {
        0.5 + 0.4 * s
    } else {
        base + 0.3 * s
    }
}
