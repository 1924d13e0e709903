//! Writes the seed corpora of the fuzz targets into `fuzz/corpus/<target>/`: real encoded
//! messages, frames and packets produced by the crates' own encoders, the repository's robot
//! configs, and a few chunk streams. Run after a message or format changes:
//!
//! ```text
//! cargo run --manifest-path fuzz/Cargo.toml --example gen-corpus
//! ```
//!
//! Files are named by content (`seed-<fnv hash>`), so rerunning adds nothing twice.

use std::path::{Path, PathBuf};

use vca_fuzz::executor::{self, ChunkSpec, Op};
use vca_hw_drivers::can::{CanFrame, CanId, ErrorFrame, FdFlags, cannelloni};
use vca_hw_drivers::canopen::sdo::{Request, Response};
use vca_hw_drivers::canopen::{Emcy, NmtCommand, NmtState, NodeId, ObjectAddr, pdo};
use vca_hw_drivers::dynamixel::{Instruction, Packet};
use vca_protocol::{AnyMessage, sample};

fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

fn write(dir: &Path, bytes: &[u8]) {
    std::fs::create_dir_all(dir).expect("creating the corpus folder");
    let path = dir.join(format!("seed-{:016x}", fnv(bytes)));
    std::fs::write(&path, bytes).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

/// A frame in the `can_frame` target's input layout.
fn can_input(f: &CanFrame) -> Vec<u8> {
    let mut out = f.linux_can_id().to_le_bytes().to_vec();
    out.push(f.requested_len());
    out.push(f.fd_flags().map_or(0, |fl| 1 | (fl.to_linux() << 1)));
    out.extend_from_slice(f.data());
    out
}

fn frames() -> Vec<CanFrame> {
    let node = NodeId::new(3).unwrap();
    let ext = CanId::extended(0x1234_5678).unwrap();
    vec![
        NmtState::Operational.heartbeat_frame(node),
        NmtState::BootUp.heartbeat_frame(node),
        NmtCommand::Start.to_frame(None),
        NmtCommand::ResetNode.to_frame(Some(node)),
        pdo::encode_rpdo1(node, 0x000F, -123_456),
        CanFrame::standard(0x183, &[0x37, 0x06, 0x10, 0x20, 0x30, 0x40]).unwrap(),
        CanFrame::standard(
            0x083,
            &Emcy {
                code: 0x2310,
                register: 0x03,
                manufacturer: [1, 2, 3, 4, 5],
            }
            .encode(),
        )
        .unwrap(),
        CanFrame::new_remote(CanId::standard(0x703).unwrap(), 1).unwrap(),
        CanFrame::new(ext, &[0xde, 0xad, 0xbe, 0xef]).unwrap(),
        CanFrame::new_fd(
            ext,
            &[7; 12],
            FdFlags {
                brs: true,
                esi: false,
            },
        )
        .unwrap(),
        CanFrame::new_fd(
            CanId::standard(0x123).unwrap(),
            &[1; 64],
            FdFlags::default(),
        )
        .unwrap(),
        ErrorFrame::BUS_OFF.to_frame(),
        ErrorFrame::RESTARTED.to_frame(),
    ]
}

fn sdo_frames() -> Vec<[u8; 8]> {
    let addr = ObjectAddr::new(0x6064, 0);
    vec![
        Request::InitiateUpload { addr }.encode(),
        Request::InitiateDownload {
            addr,
            expedited: true,
            size: Some(4),
            data: [1, 2, 3, 4],
        }
        .encode(),
        Request::UploadSegment { toggle: true }.encode(),
        Response::InitiateUpload {
            addr,
            expedited: true,
            size: Some(4),
            data: [0x10, 0x20, 0x30, 0x40],
        }
        .encode(),
        Response::InitiateUpload {
            addr,
            expedited: false,
            size: Some(10),
            data: [0; 4],
        }
        .encode(),
        Response::UploadSegment {
            toggle: false,
            last: false,
            len: 7,
            data: *b"VCA-sim",
        }
        .encode(),
        Response::UploadSegment {
            toggle: true,
            last: true,
            len: 3,
            data: [b'd', b'r', b'v', 0, 0, 0, 0],
        }
        .encode(),
        Response::InitiateDownload { addr }.encode(),
        Response::DownloadSegment { toggle: false }.encode(),
    ]
}

/// An SDO client session in the `canopen_sdo` target's layout: the mode byte, then responses
/// (length byte `8`, then the frame) and ticks.
fn sdo_session(mode: u8, responses: &[[u8; 8]]) -> Vec<u8> {
    let mut out = vec![mode];
    for r in responses {
        out.push(8);
        out.extend_from_slice(r);
    }
    out.push(0x80 | 20); // 20 ms later: a timeout if still busy
    out
}

fn chunk(length: u8, base: u8, slope: i8) -> ChunkSpec {
    ChunkSpec {
        seq_step: 1,
        length,
        base: [base; 16],
        slope: [slope; 16],
        ..ChunkSpec::default()
    }
}

fn streams() -> Vec<Vec<Op>> {
    vec![
        // A steady worker: a 50-action chunk every 5 policy ticks.
        (0..20)
            .flat_map(|i| [Op::Chunk(chunk(50, 100 + i, 1)), Op::Ticks(24)])
            .collect(),
        // A jump far away, then starvation and a chunk back home.
        vec![
            Op::Chunk(chunk(20, 0, 0)),
            Op::Ticks(200),
            Op::LongWait(100),
            Op::Chunk(chunk(50, 255, -5)),
            Op::Ticks(250),
        ],
        // Bad chunks between good ones: NaN, out of range, wrong dimension, duplicates, e-stop.
        vec![
            Op::Chunk(chunk(50, 128, 0)),
            Op::Chunk(ChunkSpec {
                poison: Some((7, 0)),
                ..chunk(50, 10, 3)
            }),
            Op::Chunk(ChunkSpec {
                escape: true,
                ..chunk(50, 250, 5)
            }),
            Op::Chunk(ChunkSpec {
                dim_delta: 1,
                ..chunk(50, 10, 0)
            }),
            Op::Chunk(ChunkSpec {
                seq_step: 0,
                ..chunk(50, 10, 0)
            }),
            Op::Ticks(100),
            Op::Clear,
            Op::Ticks(50),
            Op::Chunk(ChunkSpec {
                age: 3,
                ..chunk(30, 60, -2)
            }),
            Op::Ticks(200),
        ],
    ]
}

fn main() {
    let root = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/corpus"));

    let defs = AnyMessage::DEFS;
    for m in sample::all() {
        let index = defs
            .iter()
            .position(|d| d.name == m.type_name())
            .expect("a sample of a listed type");
        let mut bytes = vec![index as u8];
        bytes.extend(m.encode().expect("samples encode"));
        write(&root.join("protocol_decode"), &bytes);
    }

    for f in frames() {
        write(&root.join("can_frame"), &can_input(&f));
    }

    let sdo = sdo_frames();
    for f in &sdo {
        write(&root.join("canopen_sdo"), f);
    }
    write(&root.join("canopen_sdo"), &sdo_session(0x00, &sdo[3..4]));
    write(&root.join("canopen_sdo"), &sdo_session(0x00, &sdo[4..7]));
    write(&root.join("canopen_sdo"), &sdo_session(0x84, &sdo[7..8]));
    write(&root.join("canopen_sdo"), &sdo_session(0x8a, &sdo[7..9]));

    let all = frames();
    let mut buf = vec![0u8; 4096];
    for (seq, group) in [&all[..1], &all[..6], &all[8..], &all[..]]
        .iter()
        .enumerate()
    {
        let n = cannelloni::encode_packet(seq as u8, group, &mut buf).expect("packets encode");
        write(&root.join("cannelloni"), &buf[..n]);
    }
    let n = cannelloni::encode_packet(0, &[], &mut buf).expect("an empty packet encodes");
    write(&root.join("cannelloni"), &buf[..n]);

    let packets = [
        Packet::new(1, Instruction::Ping, vec![]),
        Packet::new(1, Instruction::Read, vec![0x84, 0x00, 0x04, 0x00]),
        Packet::status(1, 0, &[0x00, 0x08, 0x00, 0x00]),
        Packet::status(2, 0x80, &[0xff, 0xff, 0xfd, 0x10]),
        Packet::status(3, 0x02, &[]),
    ];
    let mut stream = vec![3u8]; // pushed 4 bytes at a time
    for p in &packets {
        let bytes = p.encode().expect("packets encode");
        let mut one = vec![31u8];
        one.extend_from_slice(&bytes);
        write(&root.join("dynamixel"), &one);
        stream.extend_from_slice(&bytes);
        stream.push(0x55); // line noise between packets
    }
    write(&root.join("dynamixel"), &stream);

    for name in ["robot.toml", "sim.toml"] {
        let path = vca_fuzz::config_dir().join(name);
        let text = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        write(&root.join("robot_config"), &text);
    }

    for ops in streams() {
        let bytes = executor::encode(&ops);
        assert_eq!(
            executor::decode(&bytes),
            ops,
            "the stream encoding round-trips"
        );
        write(&root.join("chunk_executor"), &bytes);
    }
    println!("seed corpora written to {}", root.display());
}
