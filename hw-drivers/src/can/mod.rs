//! The CAN transport layer: frames, the [`CanTransport`] trait and its backends.
//!
//! Read in this order:
//! 1. [`frame`]: [`CanFrame`] (classic, FD, remote, error; fixed size, validated) and the
//!    on-wire bit count with bit stuffing ([`wire_bits`]) that bus-load figures rest on.
//! 2. [`transport`]: the [`CanTransport`] trait (send / recv with timeout / try_recv / bus
//!    state), [`Received`] (frame + monotonic timestamp), and the real-time contract.
//! 3. A backend:
//!    - [`virtual_bus`]: in-process bus with arbitration, a bit-rate model, load measurement and
//!      seeded fault injection, on an injectable [`Clock`] (unit and hardware-in-the-loop tests);
//!    - [`udp_bus`]: cross-process bus over UDP in the cannelloni format through a [`UdpHub`]
//!      (separate processes, e.g. rt-core and the simulated drives), with the [`cannelloni`]
//!      codec beside it, and [`hub_noise`] for frame loss, duplication and delay in the hub;
//!    - `socketcan` (feature `socketcan`, Linux): real interfaces (`can0`, `vcan0`).
//!
//! Time is in nanoseconds on a [`Clock`]: [`MonotonicClock`] for real transports,
//! [`ManualClock`] for simulations.

pub mod cannelloni;
mod clock;
mod error;
pub mod frame;
pub mod hub_noise;
mod ring;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod socketcan;
pub mod transport;
pub mod udp_bus;
pub mod virtual_bus;

pub use clock::{Clock, ManualClock, MonotonicClock};
pub use error::{CanError, FrameError};
pub use frame::{
    BitRate, BusState, CanFrame, CanId, ErrorFrame, ExtendedId, FdFlags, FrameKind, StandardId,
    Stuffing, WireBits, classic_frame_bits, wire_bits,
};
pub use hub_noise::{HubCorruption, HubNoise};
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub use socketcan::SocketCan;
pub use transport::{CanTransport, Received, TimestampSource};
pub use udp_bus::{HubStats, UdpEndpoint, UdpEndpointConfig, UdpHub, UdpStats};
pub use virtual_bus::{
    BusStats, EndpointConfig, FaultConfig, VirtualBus, VirtualBusConfig, VirtualEndpoint,
};

// Every transport can be moved to the thread that drives it.
const _: () = {
    const fn is_send<T: Send>() {}
    is_send::<VirtualEndpoint>();
    is_send::<VirtualBus>();
    is_send::<UdpEndpoint>();
    is_send::<UdpHub>();
    #[cfg(all(feature = "socketcan", target_os = "linux"))]
    is_send::<SocketCan>();
};
