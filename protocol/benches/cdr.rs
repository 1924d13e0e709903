//! CDR encode/decode figures, one `name value unit` line each:
//! `cargo bench -p vca-protocol --bench cdr`.
//!
//! Each figure is the median over 25 batches of the time per message; the batch size is chosen so
//! a batch takes about 20 ms. GB/s counts encoded bytes.

use std::hint::black_box;

use vca_protocol::msg::{ActionChunk, Image};
use vca_protocol::{DecodeLimits, Message, decode, encode_into, sample};

use vca_test_support::median_time_per_call as time_per_call;

fn bench<M: Message>(name: &str, msg: &M) {
    let mut buf = Vec::new();
    encode_into(msg, &mut buf).expect("sample encodes");
    let bytes = buf.len() as f64;
    let enc = time_per_call(|| encode_into(black_box(msg), &mut buf).unwrap());
    let encoded = buf.clone();
    let dec = time_per_call(|| {
        black_box(decode::<M>(black_box(&encoded), DecodeLimits::DEFAULT).unwrap());
    });
    println!("{name}_bytes {bytes} B");
    println!("{name}_encode {:.0} ns/msg", enc * 1e9);
    println!("{name}_encode_throughput {:.3} GB/s", bytes / enc / 1e9);
    println!("{name}_decode {:.0} ns/msg", dec * 1e9);
    println!("{name}_decode_throughput {:.3} GB/s", bytes / dec / 1e9);
}

fn main() {
    // `cargo test --benches` runs bench targets with `--bench` absent: keep that quick.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let chunk: ActionChunk = sample::action_chunk(100, 14);
    bench("cdr_action_chunk_k100_d14", &chunk);
    let image: Image = sample::image(640, 480);
    bench("cdr_image_640x480_rgb8", &image);
}
