//! Round-trip latency of one CAN frame over the UDP bus on loopback: endpoint A sends, an echo
//! thread on endpoint B sends it back, A receives; through a [`UdpHub`] (the cross-process
//! topology) and point to point. 10,000 timed rounds after 500 warm-up rounds.
//!
//! Output: `name value unit` lines. Run with
//! `cargo bench -p vca-hw-drivers --bench udp_bus`.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use vca_hw_drivers::can::{CanFrame, CanTransport, UdpEndpoint, UdpHub};

const WARMUP: usize = 500;
const ROUNDS: usize = 10_000;

fn any() -> SocketAddr {
    "127.0.0.1:0".parse().expect("address")
}

/// Runs the echo loop on `b` until a frame with id 0x7FF arrives.
fn spawn_echo(mut b: UdpEndpoint) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        loop {
            match b.recv(Duration::from_secs(5)) {
                Ok(Some(r)) if r.frame.id().as_raw() == 0x7FF => return,
                Ok(Some(r)) => b.send(&r.frame).expect("echo send"),
                Ok(None) => panic!("echo timed out"),
                Err(e) => panic!("echo: {e}"),
            }
        }
    })
}

/// Round-trip times in nanoseconds, sorted.
fn measure(a: &mut UdpEndpoint) -> Vec<u64> {
    let mut times = Vec::with_capacity(ROUNDS);
    for i in 0..WARMUP + ROUNDS {
        let f = CanFrame::standard(0x181, &(i as u64).to_le_bytes()).expect("frame");
        let t = Instant::now();
        a.send(&f).expect("send");
        let back = a
            .recv(Duration::from_secs(5))
            .expect("recv")
            .expect("round trip lost");
        let dt = t.elapsed();
        assert_eq!(back.frame, f);
        if i >= WARMUP {
            times.push(u64::try_from(dt.as_nanos()).unwrap_or(u64::MAX));
        }
    }
    a.send(&CanFrame::standard(0x7FF, &[]).expect("frame"))
        .expect("stop");
    times.sort_unstable();
    times
}

fn report(name: &str, times: &[u64]) {
    let pct = |p: f64| times[((times.len() as f64 - 1.0) * p).round() as usize] as f64 / 1e3;
    let mean = times.iter().sum::<u64>() as f64 / times.len() as f64 / 1e3;
    println!("{name}_round_trip_p50 {:.1} us", pct(0.50));
    println!("{name}_round_trip_p99 {:.1} us", pct(0.99));
    println!("{name}_round_trip_max {:.1} us", pct(1.0));
    println!("{name}_round_trip_mean {mean:.1} us");
    println!("{name}_rounds {} count", times.len());
}

fn main() {
    // Through the hub: A -> hub -> B -> hub -> A (four UDP hops, two thread hand-offs).
    let hub = UdpHub::bind(any()).expect("hub");
    let mut a = UdpEndpoint::connect(any(), hub.local_addr()).expect("a");
    let b = UdpEndpoint::connect(any(), hub.local_addr()).expect("b");
    while hub.stats().peers < 2 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let echo = spawn_echo(b);
    let times = measure(&mut a);
    echo.join().expect("echo thread");
    report("udp_hub", &times);
    assert_eq!(a.stats().lost_packets, 0);

    // Point to point: A -> B -> A (two UDP hops).
    let mut a = UdpEndpoint::connect(any(), "127.0.0.1:9".parse().expect("addr")).expect("a");
    let b = UdpEndpoint::connect(any(), a.local_addr().expect("addr")).expect("b");
    a.set_remote(b.local_addr().expect("addr")).expect("remote");
    let echo = spawn_echo(b);
    let times = measure(&mut a);
    echo.join().expect("echo thread");
    report("udp_direct", &times);
}
