//! # vca-tests: cross-process tests
//!
//! Scenarios that run several VCA-rs processes at once (rt-core, simulated drives, ml-worker,
//! console) and assert on what crosses between them. Helpers shared by those scenarios live
//! here; the scenarios are in `tests/tests/`.

use std::net::TcpListener;

/// A TCP port on 127.0.0.1 that was free a moment ago, for a zenoh endpoint of a test process.
pub fn free_loopback_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("binding 127.0.0.1:0")
}

/// A zenoh TCP endpoint on a free loopback port: `tcp/127.0.0.1:PORT`.
pub fn loopback_endpoint() -> String {
    format!("tcp/127.0.0.1:{}", free_loopback_port())
}

pub mod soak;
