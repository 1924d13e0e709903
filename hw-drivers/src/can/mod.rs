//! The CAN transport layer: frames, the [`CanTransport`] trait and its backends.
//!
//! Read in this order:
//! 1. [`frame`]: [`CanFrame`] (classic, FD, remote, error; fixed size, validated) and the
//!    on-wire bit count with bit stuffing ([`wire_bits`]) that bus-load figures rest on.
//! 2. [`transport`]: the [`CanTransport`] trait (send / recv with timeout / try_recv / bus
//!    state), [`Received`] (frame + monotonic timestamp), and the real-time contract.
//! 3. A backend:
//!    - `virtual_bus` (feature `sim`): in-process bus with arbitration, a bit-rate model, load
//!      measurement and seeded fault injection, on an injectable [`Clock`] (unit and
//!      hardware-in-the-loop tests);
//!    - [`udp_bus`]: cross-process bus over UDP in the cannelloni format, with the
//!      [`cannelloni`] codec beside it: an endpoint talks to a cannelloni gateway, another
//!      endpoint, or (feature `sim`) the `udp_hub` relay (separate processes, e.g. rt-core and
//!      the simulated drives) with `hub_noise` for frame loss, duplication and delay in it;
//!    - `socketcan` (feature `socketcan`, Linux): real interfaces (`can0`, `vcan0`).
//!
//! The simulated wires (`virtual_bus`, `udp_hub`, `hub_noise`) are test doubles: they sit behind
//! the `sim` feature (on by default), which the arm computer's build leaves off.
//!
//! Time is in nanoseconds on a [`Clock`]: [`MonotonicClock`] for real transports,
//! [`ManualClock`] for simulations.

pub mod cannelloni;
mod clock;
mod error;
pub mod frame;
#[cfg(feature = "sim")]
pub mod hub_noise;
mod ring;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod socketcan;
pub mod transport;
pub mod udp_bus;
#[cfg(feature = "sim")]
pub mod udp_hub;
#[cfg(feature = "sim")]
pub mod virtual_bus;

pub use clock::{Clock, ManualClock, MonotonicClock};
pub use error::{CanError, FrameError};
pub use frame::{
    BitRate, BusState, CanFrame, CanId, ErrorFrame, ExtendedId, FdFlags, FrameKind, StandardId,
    Stuffing, WireBits, classic_frame_bits, wire_bits,
};
#[cfg(feature = "sim")]
pub use hub_noise::{HubCorruption, HubNoise};
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub use socketcan::SocketCan;
pub use transport::{CanTransport, Received, TimestampSource};
pub use udp_bus::{UdpEndpoint, UdpEndpointConfig, UdpStats};
#[cfg(feature = "sim")]
pub use udp_hub::{HubStats, UdpHub};
#[cfg(feature = "sim")]
pub use virtual_bus::{
    BusStats, EndpointConfig, FaultConfig, VirtualBus, VirtualBusConfig, VirtualEndpoint,
};

// Every transport can be moved to the thread that drives it.
const _: () = {
    const fn is_send<T: Send>() {}
    #[cfg(feature = "sim")]
    is_send::<VirtualEndpoint>();
    #[cfg(feature = "sim")]
    is_send::<VirtualBus>();
    is_send::<UdpEndpoint>();
    #[cfg(feature = "sim")]
    is_send::<UdpHub>();
    #[cfg(all(feature = "socketcan", target_os = "linux"))]
    is_send::<SocketCan>();
};
