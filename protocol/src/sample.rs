//! Representative, valid messages of every type: for tests, benchmarks, the CDR cross-check
//! against ROS 2 tooling, and tools that need a message to send. Values are chosen to exercise
//! the codec (fractional floats, negative numbers, strings of every alignment, nested sequences).

use crate::any::AnyMessage;
use crate::msg::*;
use crate::rle;

fn header(frame: &str) -> Header {
    Header::new(
        Time {
            sec: 1_765_650_000,
            nanosec: 123_456_789,
        },
        frame,
    )
}

/// A `width x height` rgb8 image with a deterministic gradient.
pub fn image(width: u32, height: u32) -> Image {
    let mut data = Vec::with_capacity((width * height * 3) as usize);
    for y in 0..height {
        for x in 0..width {
            data.extend_from_slice(&[(x % 256) as u8, (y % 256) as u8, ((x + y) % 256) as u8]);
        }
    }
    Image::rgb8(header("head"), width, height, data)
}

/// A chunk of `length` actions of `dim` values, `t_obs` 1000.
pub fn action_chunk(length: u32, dim: u32) -> ActionChunk {
    let actions = (0..length * dim)
        .map(|i| ((i as f32) * 0.001).sin() * 1.5 - 0.25)
        .collect();
    ActionChunk {
        header: header("robot"),
        seq: 42,
        t_obs: 1000,
        policy_rate_hz: 50.0,
        length,
        dim,
        action_space: ActionSpace::JointPositions,
        actions,
        model_id: "vca-small@3f2a9c".into(),
        inference_time_us: 31_250,
        handover: true,
    }
}

/// One valid value of every top-level message type.
pub fn all() -> Vec<AnyMessage> {
    let mut mask = vec![0u8; 8 * 6];
    for y in 2..5 {
        for x in 3..7 {
            mask[y * 8 + x] = 1;
        }
    }
    vec![
        image(5, 3).into(),
        CompressedImage {
            header: header("wrist_left"),
            format: "jpeg".into(),
            data: vec![0xff, 0xd8, 0xff, 0xe0, 0x00, 0x10, 0x4a, 0x46, 0xff, 0xd9],
        }
        .into(),
        JointState {
            header: header("robot"),
            name: vec![
                "left_joint_1".into(),
                "left_joint_2".into(),
                "left_gripper".into(),
            ],
            position: vec![0.1, -std::f64::consts::FRAC_PI_2, 0.75],
            velocity: vec![0.0, 0.25, -0.125],
            effort: vec![1.5, -2.25, 0.0],
        }
        .into(),
        Proprio {
            header: header("robot"),
            t_obs: 1000,
            num_arms: 2,
            state: (0..29)
                .map(|i| {
                    if i % 10 == 9 {
                        0.5
                    } else {
                        i as f32 * 0.1 - 1.0
                    }
                })
                .collect(),
            joint_positions: (0..14).map(|i| f64::from(i) * 0.05 - 0.3).collect(),
            joint_velocities: (0..14).map(|i| f64::from(i) * -0.01).collect(),
        }
        .into(),
        Action {
            header: header("robot"),
            t_obs: 1001,
            action_space: ActionSpace::JointPositions,
            source: ActionSource::Teleop,
            values: (0..14).map(|i| i as f32 * 0.125 - 0.5).collect(),
            handover: false,
        }
        .into(),
        action_chunk(4, 14).into(),
        Prompt {
            header: header("head"),
            seq: 7,
            class_id: 2,
            kind: PromptKind::Box,
            points: vec![
                PromptPoint {
                    x: 320.5,
                    y: 240.25,
                    positive: true,
                },
                PromptPoint {
                    x: 100.0,
                    y: 50.75,
                    positive: false,
                },
            ],
            box_xyxy: [300.0, 220.0, 350.5, 260.0],
        }
        .into(),
        Masks {
            header: header("head"),
            height: 6,
            width: 8,
            tracker_latency_us: 25_000,
            classes: vec![
                ClassMask {
                    class_id: 0,
                    present: true,
                    score: 0.875,
                    rle: rle::encode(&mask),
                },
                ClassMask {
                    class_id: 1,
                    present: false,
                    score: 0.0,
                    rle: vec![48],
                },
            ],
        }
        .into(),
        RtStatus {
            header: header("robot"),
            state: RtState::Executing,
            servo_tick: 250_000,
            policy_tick: 50_000,
            chunk_latency_ticks: 12,
            chunk_age_ms: 180.5,
            chunks_accepted: 2048,
            starvation_events: 3,
            rejected: RejectionCounters {
                malformed: 1,
                unknown_version: 2,
                non_finite: 3,
                wrong_dimension: 4,
                stale: 5,
                out_of_order: 6,
                duplicate: 7,
                out_of_range: 8,
            },
            limit_interventions: 17,
            joints: vec![
                JointHealth {
                    name: "left_joint_1".into(),
                    bus: 0,
                    node_id: 1,
                    enabled: true,
                    fault: false,
                    statusword: 0x1237,
                    fault_code: 0,
                    position: 0.5,
                    following_error: -0.001,
                    torque_permille: 125.5,
                    feedback_age_ms: 4.0,
                },
                JointHealth {
                    name: "right_gripper".into(),
                    bus: 1,
                    node_id: 7,
                    enabled: false,
                    fault: true,
                    statusword: 0x0218,
                    fault_code: 0x7500,
                    position: 0.25,
                    following_error: 0.0,
                    torque_permille: 0.0,
                    feedback_age_ms: 8.0,
                },
            ],
            loop_stats: LoopStats {
                period_target_us: 4000.0,
                period_p50_us: 4000.5,
                period_p99_us: 4050.25,
                period_max_us: 4210.0,
                overruns: 2,
                window: 1000,
            },
            buses: vec![
                BusLoad {
                    name: "can0".into(),
                    configured_load_percent: 59.5,
                    measured_load_percent: 58.25,
                    tx_frames: 2_000_000,
                    rx_frames: 3_500_000,
                    error_frames: 1,
                    bus_off: false,
                },
                BusLoad {
                    name: "can1".into(),
                    configured_load_percent: 59.5,
                    measured_load_percent: 0.0,
                    tx_frames: 10,
                    rx_frames: 0,
                    error_frames: 100,
                    bus_off: true,
                },
            ],
            estop_source: EStopSource::None,
            estop_reason: String::new(),
            operator_present: true,
            worker_alive: true,
            workspace_holds: 4,
            arm_distance_holds: 2,
            teleop: false,
        }
        .into(),
        OperatorCommand {
            header: header("console-1"),
            seq: 99,
            operator_id: "console-1".into(),
            command: CommandKind::StopEpisode,
            class_id: 0,
            task_name: "block_sorting".into(),
            outcome: EpisodeOutcome::Failure,
            failure_category: FailureCategory::Handover,
            note: "dropped during the handover".into(),
        }
        .into(),
        WorkerHealth {
            header: header("gpu-box"),
            role: WorkerRole::Both,
            tracker_model_id: "efficienttam_ti_512x512@9d1e".into(),
            policy_model_id: "vca@3f2a9c".into(),
            device: "cuda:0 (NVIDIA GeForce RTX 4070 Ti)".into(),
            tracker_latency: LatencyStats {
                p50_ms: 25.5,
                p99_ms: 31.0,
                max_ms: 40.25,
                samples: 300,
            },
            policy_latency: LatencyStats {
                p50_ms: 12.0,
                p99_ms: 15.5,
                max_ms: 20.0,
                samples: 250,
            },
            frames_received: 9000,
            frames_dropped: 12,
            chunks_published: 4500,
            input_skew_ms: 8.5,
            selected_class: 1,
            fallback: String::new(),
            last_error: "policy: frame from wrist_right is 250 ms old".into(),
            queued_classes: vec![3, 0],
        }
        .into(),
    ]
}
