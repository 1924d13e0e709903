//! Training from recorded MCAP episodes: synthetic episodes written by the recorder's own
//! `Recorder` (32x32 rgb8 frames of an `overhead` camera with two identical squares, masks of
//! two classes, proprio and the commanded `Action` stream at 50 Hz, a prompt ending the idle
//! segment), trained on through the `vca-train --episodes` binary. The adapter's samples are
//! checked against what was recorded (camera, selected mask class, chunk length and padding),
//! validation L1 must go down, the checkpoint must load and predict a chunk of the config's
//! dimensions, and a truncated episode is skipped by name while training goes on. Frames of
//! another size are resized as vca-ml resizes live frames; a camera the episodes do not record
//! is an error that names it and what was recorded; another robot's state (`Proprio.num_arms` 0)
//! trains a model of that proprio size. `--model act-lerobot` trains LeRobot's ACT on the same
//! recordings into a LeRobot policy folder, which LeRobot 0.4.4 itself loads and runs to our
//! actions.

use std::path::{Path, PathBuf};
use std::process::Command;

use vca_ml_worker::policy::vca::observation::{Image as ModelImage, Mask as ModelMask};
use vca_ml_worker::policy::vca::{Observation, VcaConfig, VcaPolicy};
use vca_ml_worker::service::frames::{resize_image, resize_mask};
use vca_ml_worker::train::{
    Dataset, EpisodeDataset, EpisodeError, EpisodeOptions, TrainConfig, Trainer,
};
use vca_protocol::msg::*;
use vca_protocol::{AnyMessage, DecodeLimits, Keys, rle, version};
use vca_recorder::{Event, Recorder, RecorderConfig, WriterOptions};

mod lerobot_common;

const ROBOT: &str = "testbot";
const CAMERA: &str = "overhead";
const STEPS: usize = 24;
const PROMPT_AT: usize = 3;
const T0: u64 = 1_765_650_000_000_000_000;
const DT: u64 = 20_000_000; // 50 Hz

/// Top-left corner of the 6x6 square of `class` at step `i` of episode `ep`, in a
/// `size`x`size` image.
fn corner(ep: usize, i: usize, class: u8, size: u32) -> (u32, u32) {
    let span = size - 6;
    let x = (ep as u32 * 5 + i as u32 + u32::from(class) * 11) % span;
    let y = (ep as u32 * 3 + u32::from(class) * 13 + i as u32 / 2) % span;
    (x, y)
}

fn in_square(x: u32, y: u32, (x0, y0): (u32, u32)) -> bool {
    x >= x0 && x < x0 + 6 && y >= y0 && y < y0 + 6
}

/// Two identical white squares on grey.
fn frame(ep: usize, i: usize, size: u32) -> Vec<u8> {
    let (a, b) = (corner(ep, i, 0, size), corner(ep, i, 1, size));
    (0..size * size)
        .flat_map(|p| {
            let (x, y) = (p % size, p / size);
            let v = if in_square(x, y, a) || in_square(x, y, b) {
                230
            } else {
                40
            };
            [v, v, v]
        })
        .collect()
}

fn square_mask(ep: usize, i: usize, class: u8, size: u32) -> Vec<u8> {
    let c = corner(ep, i, class, size);
    (0..size * size)
        .map(|p| u8::from(in_square(p % size, p / size, c)))
        .collect()
}

/// The end effector's (x, y), m: moves towards the class-0 square.
fn position(ep: usize, i: usize, size: u32) -> [f32; 2] {
    let (x, y) = corner(ep, i, 0, size);
    let f = i as f32 / STEPS as f32;
    [f * x as f32 / size as f32, f * y as f32 / size as f32]
}

/// The one-arm proprio state (10 values): ee position, the first two rotation columns
/// (identity), the gripper.
fn proprio(ep: usize, i: usize, size: u32) -> Vec<f32> {
    let [x, y] = position(ep, i, size);
    vec![x, y, 0.1, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.5]
}

/// Another robot's state (`Proprio.num_arms` 0): six joint angles (rad), as an imported
/// LeRobot dataset of an SO-100 arm carries them, nothing in VCA's layout.
fn joint_state(ep: usize, i: usize, size: u32) -> Vec<f32> {
    let [x, y] = position(ep, i, size);
    vec![3.0 * x, 3.0 * y, -2.5, 1.5, 0.3, 2.0]
}

/// The commanded target: the next (x, y).
fn action(ep: usize, i: usize, size: u32) -> Vec<f32> {
    position(ep, i + 1, size).to_vec()
}

fn feed(rec: &mut Recorder, keys: &Keys, msg: AnyMessage, t: u64) -> Event {
    let key = match &msg {
        AnyMessage::Image(m) => keys.camera(&m.header.frame_id).unwrap(),
        AnyMessage::Proprio(_) => keys.proprio(),
        AnyMessage::Action(_) => keys.action(),
        AnyMessage::Prompt(_) => keys.prompt(),
        AnyMessage::Masks(_) => keys.masks(),
        AnyMessage::OperatorCommand(_) => keys.command(),
        other => panic!("not fed: {}", other.type_name()),
    };
    let tag = version::tag(msg.type_name());
    rec.handle(&key, Some(&tag), &msg.encode().unwrap(), t)
        .unwrap()
}

fn command(command: CommandKind) -> AnyMessage {
    OperatorCommand {
        header: Header::new(Time::now(), "console"),
        seq: 1,
        operator_id: "op".into(),
        command,
        class_id: 0,
        task_name: "pick cube".into(),
        outcome: if command == CommandKind::StopEpisode {
            EpisodeOutcome::Success
        } else {
            EpisodeOutcome::None
        },
        failure_category: FailureCategory::None,
        note: String::new(),
    }
    .into()
}

/// Records `episodes` episodes of `size`x`size` frames into `dir` through the recorder, with
/// the one-arm proprio state; returns their files.
fn record(dir: &Path, episodes: usize, size: u32) -> Vec<PathBuf> {
    record_states(dir, episodes, size, 1, proprio)
}

/// [`record`] with the state `state` of `num_arms` arms (0: another robot's layout).
fn record_states(
    dir: &Path,
    episodes: usize,
    size: u32,
    num_arms: u8,
    state: fn(usize, usize, u32) -> Vec<f32>,
) -> Vec<PathBuf> {
    let keys = Keys::new(ROBOT).unwrap();
    let mut rec = Recorder::new(RecorderConfig {
        dir: dir.to_owned(),
        robot: ROBOT.into(),
        config_sha256: "00ff".into(),
        writer: WriterOptions::default(),
        limits: DecodeLimits::DEFAULT,
    });
    let prompt = vca_protocol::sample::all()
        .into_iter()
        .find_map(|m| match m {
            AnyMessage::Prompt(p) => Some(p),
            _ => None,
        })
        .unwrap();
    let mut files = Vec::new();
    for ep in 0..episodes {
        let t0 = T0 + ep as u64 * 10_000_000_000;
        let t_step = |i: usize| t0 + 1_000_000_000 + i as u64 * DT;
        assert!(matches!(
            feed(&mut rec, &keys, command(CommandKind::StartEpisode), t0),
            Event::Started(_)
        ));
        for i in 0..STEPS {
            let t = t_step(i);
            let stamp = Time::from_nanos((t - 5_000_000) as i64);
            let image = Image {
                header: Header::new(stamp, CAMERA),
                height: size,
                width: size,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: size * 3,
                data: frame(ep, i, size),
            };
            feed(&mut rec, &keys, image.into(), t - 4_000_000);
            let classes = [0u8, 1]
                .iter()
                .map(|&c| ClassMask {
                    class_id: c,
                    present: i >= PROMPT_AT,
                    score: 0.9,
                    rle: rle::encode(&if i >= PROMPT_AT {
                        square_mask(ep, i, c, size)
                    } else {
                        vec![0; (size * size) as usize]
                    }),
                })
                .collect();
            let masks = Masks {
                header: Header::new(stamp, CAMERA),
                height: size,
                width: size,
                tracker_latency_us: 1000,
                classes,
            };
            feed(&mut rec, &keys, masks.into(), t - 3_000_000);
            if i == PROMPT_AT {
                let mut p = prompt.clone();
                p.header = Header::new(Time::from_nanos(t as i64), CAMERA);
                assert_eq!(feed(&mut rec, &keys, p.into(), t - 1), Event::IdleEnded);
            }
            let state = Proprio {
                header: Header::new(Time::from_nanos(t as i64), "robot"),
                t_obs: i as u64,
                num_arms,
                state: state(ep, i, size),
                joint_positions: vec![0.1; 7],
                joint_velocities: vec![],
            };
            feed(&mut rec, &keys, state.into(), t);
            let commanded = Action {
                header: Header::new(Time::from_nanos(t as i64 + 1000), "robot"),
                t_obs: i as u64,
                action_space: ActionSpace::JointPositions,
                source: ActionSource::Teleop,
                values: action(ep, i, size),
                handover: false,
            };
            feed(&mut rec, &keys, commanded.into(), t + 1000);
        }
        let stop = feed(
            &mut rec,
            &keys,
            command(CommandKind::StopEpisode),
            t_step(STEPS) + 1,
        );
        let Event::Stopped(path) = stop else {
            panic!("stop: {stop:?}")
        };
        files.push(path);
    }
    files
}

fn vca_train(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vca-train"))
        .args(args)
        .env("RUST_LOG", "info")
        .output()
        .unwrap()
}

/// vca-small (one 32x32 `overhead` camera, masked; 2-D actions; K = 4) with the 10-D proprio
/// of one arm.
fn small() -> VcaConfig {
    VcaConfig {
        name: "vca-small-one-arm".into(),
        proprio_dim: 10,
        ..VcaConfig::named("vca-small").unwrap()
    }
}

#[test]
fn vca_train_learns_from_recorded_episodes_and_the_checkpoint_predicts() {
    let dir = tempfile::tempdir().unwrap();
    let episodes = dir.path().join("episodes");
    std::fs::create_dir(&episodes).unwrap();
    let files = record(&episodes, 6, 32);
    let config = small();
    let k = config.chunk_size as usize;

    // The adapter against what was recorded.
    let data = EpisodeDataset::open(&episodes, &config, &EpisodeOptions::default()).unwrap();
    assert!(data.skipped().is_empty(), "{:?}", data.skipped());
    assert_eq!(
        data.episode_files(),
        files.iter().map(PathBuf::as_path).collect::<Vec<_>>()
    );
    assert_eq!(data.len(), 6 * STEPS);
    for (index, (ep, i)) in [(0, 0), (0, 10), (2, STEPS - 2), (5, STEPS - 1)]
        .into_iter()
        .map(|(ep, i)| (ep * STEPS + i, (ep, i)))
    {
        let s = data.get(index).unwrap();
        assert_eq!(s.episode, ep);
        assert_eq!(s.idle, i < PROMPT_AT, "idle at {i}");
        assert_eq!(data.meta(index).unwrap().idle, s.idle);
        assert_eq!((s.images.len(), s.masks.len()), (1, 1));
        assert_eq!((s.images[0].height, s.images[0].width), (32, 32));
        assert_eq!(s.images[0].data, frame(ep, i, 32));
        let mask = if i >= PROMPT_AT {
            square_mask(ep, i, 0, 32)
        } else {
            vec![0; 32 * 32]
        };
        assert_eq!(s.masks[0].data, mask, "the class-0 mask at {ep}/{i}");
        assert_eq!(s.proprio, proprio(ep, i, 32));
        assert_eq!((s.actions.len(), s.action_is_pad.len()), (k * 2, k));
        for j in 0..k {
            assert_eq!(s.action_is_pad[j], i + j >= STEPS, "pad {i}+{j}");
            let src = (i + j).min(STEPS - 1);
            assert_eq!(&s.actions[j * 2..j * 2 + 2], action(ep, src, 32).as_slice());
        }
    }
    let class1 = EpisodeDataset::open(
        &episodes,
        &config,
        &EpisodeOptions {
            mask_class: 1,
            ..EpisodeOptions::default()
        },
    )
    .unwrap();
    assert_eq!(
        class1.get(10).unwrap().masks[0].data,
        square_mask(0, 10, 1, 32)
    );

    // The validation L1 of the untrained model: the same seed gives the binary's initial
    // weights and split.
    let train = TrainConfig {
        steps: 30,
        batch_size: 12,
        lr: 1e-3,
        backbone_lr: 1e-3,
        seed: 3,
        val_fraction: 0.34,
        ..TrainConfig::default()
    };
    let before = Trainer::new(config.clone(), train, &data)
        .unwrap()
        .validate(&data)
        .unwrap()
        .expect("validation episodes");

    let config_file = dir.path().join("vca-small-one-arm.json");
    std::fs::write(&config_file, serde_json::to_string(&config).unwrap()).unwrap();
    let out = dir.path().join("ckpt");
    let run = vca_train(&[
        "--episodes",
        episodes.to_str().unwrap(),
        "--config",
        config_file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "30",
        "--batch-size",
        "12",
        "--lr",
        "1e-3",
        "--backbone-lr",
        "1e-3",
        "--seed",
        "3",
        "--val-fraction",
        "0.34",
        "--val-every",
        "10",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "vca-train failed:\n{stderr}");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("train_state.json")).unwrap())
            .unwrap();
    assert_eq!(state["step"], 30);
    let val: Vec<f64> = state["val_history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p[1].as_f64().unwrap())
        .collect();
    println!("val_l1 before {before:.4}, at steps 10, 20, 30 {val:?}");
    assert_eq!(val.len(), 3, "{state}");
    let after = *val.last().unwrap();
    assert!(after < 0.8 * before, "validation L1 {before} -> {val:?}");
    assert!(after < val[0], "validation L1 {val:?}");

    // The checkpoint loads and predicts a K x A chunk from a recorded observation.
    let policy = VcaPolicy::load(&out, None).unwrap();
    let s = data.get(3 * STEPS + 8).unwrap();
    let mut obs = Observation {
        proprio: s.proprio.clone(),
        ..Observation::default()
    };
    obs.images.insert(CAMERA.into(), s.images[0].clone());
    obs.masks.insert(CAMERA.into(), s.masks[0].clone());
    let chunk = policy.predict_chunk(&obs).unwrap();
    assert_eq!((chunk.chunk_size, chunk.action_dim), (k, 2));
    assert_eq!(chunk.actions.len(), k * 2);
    assert!(chunk.actions.iter().all(|v| v.is_finite()));
}

#[test]
fn a_truncated_episode_is_skipped_by_name_and_training_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let episodes = dir.path().join("episodes");
    std::fs::create_dir(&episodes).unwrap();
    let files = record(&episodes, 3, 32);
    let bytes = std::fs::read(&files[0]).unwrap();
    let truncated = episodes.join("zz_truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();

    let data = EpisodeDataset::open(&episodes, &small(), &EpisodeOptions::default()).unwrap();
    assert_eq!(data.episode_files().len(), 3);
    assert_eq!(data.skipped().len(), 1);
    assert!(
        data.skipped()[0].contains("zz_truncated.mcap") && data.skipped()[0].contains("offset"),
        "{:?}",
        data.skipped()
    );

    let config_file = dir.path().join("vca-small-one-arm.json");
    std::fs::write(&config_file, serde_json::to_string(&small()).unwrap()).unwrap();
    let out = dir.path().join("ckpt");
    let run = vca_train(&[
        "--episodes",
        episodes.to_str().unwrap(),
        "--config",
        config_file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "3",
        "--batch-size",
        "4",
        "--val-every",
        "3",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "vca-train failed:\n{stderr}");
    assert!(
        stderr.contains("zz_truncated.mcap") && stderr.contains("skipped"),
        "no warning naming the truncated episode:\n{stderr}"
    );
    assert!(VcaPolicy::load(&out, None).is_ok());

    // Resuming reads the episodes for the checkpoint's config (no --config: vca-small's 2-D
    // proprio would not fit).
    let run = vca_train(&[
        "--episodes",
        episodes.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resume",
        "--steps",
        "4",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "vca-train --resume failed:\n{stderr}");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("train_state.json")).unwrap())
            .unwrap();
    assert_eq!(state["step"], 4);
    assert!(state["train"].get("init_from").is_none(), "not a fine-tune");

    // A fine-tune of it (`--init-from`): a new run from step 0 under its own schedule, with
    // the checkpoint's model (no --config) and statistics; --resume alongside is refused.
    let tuned = dir.path().join("tuned");
    let run = vca_train(&[
        "--episodes",
        episodes.to_str().unwrap(),
        "--init-from",
        out.to_str().unwrap(),
        "--out",
        tuned.to_str().unwrap(),
        "--steps",
        "2",
        "--lr",
        "1e-4",
        "--lr-decay-from",
        "0",
        "--batch-size",
        "4",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success(),
        "vca-train --init-from failed:\n{stderr}"
    );
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tuned.join("train_state.json")).unwrap())
            .unwrap();
    assert_eq!(state["step"], 2);
    assert_eq!(state["train"]["init_from"], out.to_str().unwrap());
    assert_eq!(
        std::fs::read_to_string(tuned.join("stats.json")).unwrap(),
        std::fs::read_to_string(out.join("stats.json")).unwrap()
    );
    let run = vca_train(&[
        "--episodes",
        episodes.to_str().unwrap(),
        "--init-from",
        out.to_str().unwrap(),
        "--resume",
        "--out",
        tuned.to_str().unwrap(),
    ]);
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("cannot be used with"));
}

/// `vca-train --robot robot.toml --model vca-small`: the views come from the robot config's
/// cameras (the mask on the tracker's camera), the proprio and action sizes from the episodes,
/// the size from `--resolution`; 40x40 recordings are resized to it; the checkpoint says so and
/// predicts. A robot config whose tracker camera it lacks is refused, naming both.
#[test]
fn vca_train_fits_the_named_model_to_the_robot_and_its_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let episodes = dir.path().join("episodes");
    std::fs::create_dir(&episodes).unwrap();
    record(&episodes, 2, 40);
    let robot = dir.path().join("robot.toml");
    let robot_toml = |tracker: &str| {
        format!(
            "[ml]\ntracker_camera = \"{tracker}\"\n\n[[camera]]\nname = \"{CAMERA}\"\nwidth = 40\nheight = 40\n"
        )
    };
    std::fs::write(&robot, robot_toml(CAMERA)).unwrap();
    let out = dir.path().join("ckpt");
    let train = |episodes: &Path, out: &Path| {
        vca_train(&[
            "--episodes",
            episodes.to_str().unwrap(),
            "--robot",
            robot.to_str().unwrap(),
            "--model",
            "vca-small",
            "--resolution",
            "32x24",
            "--out",
            out.to_str().unwrap(),
            "--steps",
            "2",
            "--batch-size",
            "4",
            "--val-every",
            "2",
            "--quiet",
        ])
    };
    let run = train(&episodes, &out);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "vca-train --robot failed:\n{stderr}");
    assert!(stderr.contains("model fitted to the robot"), "{stderr}");
    assert!(stderr.contains("frames resized"), "{stderr}");
    let config: VcaConfig =
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(config.cameras.len(), 1);
    let cam = &config.cameras[0];
    assert_eq!(
        (cam.name.as_str(), cam.width, cam.height, cam.masked),
        (CAMERA, 32, 24, true)
    );
    assert_eq!((config.proprio_dim, config.action_dim), (10, 2));
    let named = VcaConfig::named("vca-small").unwrap();
    assert_eq!(
        (config.image_encoder, config.dim_model, config.chunk_size),
        (named.image_encoder, named.dim_model, named.chunk_size)
    );
    let policy = VcaPolicy::load(&out, None).unwrap();
    let obs = Observation {
        images: [(
            CAMERA.to_owned(),
            ModelImage {
                height: 24,
                width: 32,
                data: vec![90; 24 * 32 * 3],
            },
        )]
        .into(),
        masks: [(CAMERA.to_owned(), ModelMask::empty(24, 32))].into(),
        proprio: vec![0.0; 10],
    };
    let chunk = policy.predict_chunk(&obs).unwrap();
    assert_eq!(chunk.actions.len(), named.chunk_size as usize * 2);

    // Another robot's state (an imported LeRobot dataset's joint positions): the proprio
    // size comes from the recording as well.
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    record_states(&other, 2, 40, 0, joint_state);
    let out_other = dir.path().join("ckpt-other");
    let run = train(&other, &out_other);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "another robot's state:\n{stderr}");
    let config: VcaConfig =
        serde_json::from_str(&std::fs::read_to_string(out_other.join("config.json")).unwrap())
            .unwrap();
    assert_eq!((config.proprio_dim, config.action_dim), (6, 2));
    let policy = VcaPolicy::load(&out_other, None).unwrap();
    let chunk = policy
        .predict_chunk(&Observation {
            proprio: joint_state(0, 5, 40),
            ..obs.clone()
        })
        .unwrap();
    assert_eq!(chunk.actions.len(), named.chunk_size as usize * 2);

    std::fs::write(&robot, robot_toml("head")).unwrap();
    let run = train(&episodes, &dir.path().join("ckpt2"));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains("\"head\"") && stderr.contains(&format!("robot's cameras: {CAMERA}")),
        "{stderr}"
    );
}

#[test]
fn vca_train_trains_lerobot_s_act_into_a_folder_lerobot_runs_to_our_actions() {
    use tch::{Device, Kind, Tensor};
    use vca_ml_worker::policy::act::LerobotAct;

    let dir = tempfile::tempdir().unwrap();
    let episodes = dir.path().join("episodes");
    std::fs::create_dir(&episodes).unwrap();
    record(&episodes, 3, 40);
    let robot = dir.path().join("robot.toml");
    std::fs::write(
        &robot,
        format!("[[camera]]\nname = \"{CAMERA}\"\nwidth = 40\nheight = 40\n"),
    )
    .unwrap();
    let out = dir.path().join("act");
    let run = vca_train(&[
        "--episodes",
        episodes.to_str().unwrap(),
        "--robot",
        robot.to_str().unwrap(),
        "--model",
        "act-lerobot",
        "--resolution",
        "32x24",
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "3",
        "--batch-size",
        "2",
        "--lr",
        "1e-5",
        "--val-every",
        "3",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success(),
        "vca-train --model act-lerobot failed:\n{stderr}"
    );
    assert!(
        stderr.contains("act-lerobot fitted to the robot"),
        "{stderr}"
    );
    for f in [
        "config.json",
        "model.safetensors",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
        "optimizer.safetensors",
        "train_state.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Ours: the robot's camera at the chosen size, the recorded proprio and actions.
    let policy = LerobotAct::load(&out, Device::Cpu).unwrap();
    let c = policy.config();
    let mut features: Vec<(&str, Vec<i64>)> = c
        .input_features
        .0
        .iter()
        .map(|(k, f)| (k.as_str(), f.shape.clone()))
        .collect();
    features.sort();
    assert_eq!(
        features,
        [
            ("observation.images.overhead", vec![3, 24, 32]),
            ("observation.state", vec![10])
        ]
    );
    assert_eq!((c.action_dim(), c.dropout), (2, 0.1));
    tch::manual_seed(3);
    let obs = [
        (
            "observation.state".to_owned(),
            Tensor::rand([1, 10], (Kind::Float, Device::Cpu)),
        ),
        (
            "observation.images.overhead".to_owned(),
            Tensor::rand([1, 3, 24, 32], (Kind::Float, Device::Cpu)),
        ),
    ];
    let ours = policy
        .predict_action_chunk(
            &obs.iter()
                .map(|(k, t)| (k.clone(), t.shallow_clone()))
                .collect(),
        )
        .unwrap();
    assert_eq!(ours.size(), [1, 100, 2]);
    // LeRobot loads the folder and gives the same actions.
    let Some(python) = lerobot_common::lerobot_python() else {
        return;
    };
    let io_in = dir.path().join("io.safetensors");
    let named: Vec<(String, Tensor)> = obs
        .iter()
        .map(|(k, t)| (format!("obs/{k}"), t.shallow_clone()))
        .collect();
    Tensor::write_safetensors(&named, &io_in).unwrap();
    let io_out = dir.path().join("actions.safetensors");
    let lerobot = Command::new(python)
        .arg(lerobot_common::script())
        .arg("run")
        .args([&out, &io_in, &io_out])
        .output()
        .unwrap();
    assert!(
        lerobot.status.success(),
        "LeRobot could not run the folder:\n{}",
        String::from_utf8_lossy(&lerobot.stderr)
    );
    let theirs = Tensor::read_safetensors(&io_out)
        .unwrap()
        .into_iter()
        .find(|(k, _)| k == "actions")
        .unwrap()
        .1;
    let d = (&ours - &theirs).abs().max().double_value(&[]);
    eprintln!("act-lerobot trained by vca-train, in LeRobot: max diff {d:.3e}");
    assert!(d <= 1e-4, "LeRobot's actions differ by {d:e}");
    // The run resumes as a VCA run does, and is still a folder LeRobot's layout.
    let again = vca_train(&[
        "--episodes",
        episodes.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resume",
        "--steps",
        "5",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(
        again.status.success(),
        "resuming the act-lerobot run:\n{stderr}"
    );
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("train_state.json")).unwrap())
            .unwrap();
    assert_eq!(state["step"], 5);
    let resumed = LerobotAct::load(&out, Device::Cpu).unwrap();
    let moved = (&resumed
        .predict_action_chunk(
            &obs.iter()
                .map(|(k, t)| (k.clone(), t.shallow_clone()))
                .collect(),
        )
        .unwrap()
        - &ours)
        .abs()
        .max()
        .double_value(&[]);
    assert!(moved > 0.0, "two more steps changed nothing");
}

#[test]
fn missing_empty_and_mismatched_folders_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ckpt");
    let missing = dir.path().join("no_such_folder");
    let empty = dir.path().join("empty_folder");
    std::fs::create_dir(&empty).unwrap();
    std::fs::write(empty.join("notes.txt"), b"not an episode").unwrap();
    for folder in [&missing, &empty] {
        let run = vca_train(&[
            "--episodes",
            folder.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success());
        assert!(
            stderr.contains(folder.to_str().unwrap()),
            "the error does not name {}:\n{stderr}",
            folder.display()
        );
    }
    assert!(!out.exists());

    // 24x24 frames for a config of 32x32 images: resized as vca-ml resizes live frames
    // (bilinear images, nearest masks), so each sample is what serving feeds the network.
    let wrong = dir.path().join("wrong_size");
    std::fs::create_dir(&wrong).unwrap();
    record(&wrong, 1, 24);
    let resized = EpisodeDataset::open(&wrong, &small(), &EpisodeOptions::default()).unwrap();
    let raw = resized.recorded();
    for i in [0, raw.len() / 2, raw.len() - 1] {
        let (s, r) = (resized.get(i).unwrap(), raw.get(i).unwrap());
        let recorded = ModelImage {
            height: r.images[0].height,
            width: r.images[0].width,
            data: r.images[0].data.clone(),
        };
        assert_eq!((recorded.height, recorded.width), (24, 24));
        assert_eq!(s.images[0], resize_image(&recorded, 32, 32), "sample {i}");
        let mask = ModelMask {
            height: r.masks[0].height,
            width: r.masks[0].width,
            data: r.masks[0].data.clone(),
        };
        assert_eq!(s.masks[0], resize_mask(&mask, 32, 32), "sample {i}");
        assert!(
            s.masks[0].data.contains(&1) == mask.data.contains(&1),
            "sample {i}: the mask survives the resize"
        );
    }
    // A config whose camera is not one the episodes record (the first try: the model's
    // `overhead` against a robot's `head`): no sample, and the error says which camera, what
    // was recorded and what to change, counted.
    let mut head = small();
    head.cameras[0].name = "head".into();
    let err = EpisodeDataset::open(&wrong, &head, &EpisodeOptions::default()).unwrap_err();
    assert!(matches!(err, EpisodeError::NoSamples { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("timesteps have no frame of camera head within 200 ms")
            && text.contains("no episode records it; they record overhead")
            && text.contains("name the model's cameras as recorded"),
        "{text}"
    );
    // A config whose action dimension is not the recorded one.
    let mut three = small();
    three.action_dim = 3;
    let err = EpisodeDataset::open(&wrong, &three, &EpisodeOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            EpisodeError::Dimension {
                what: "action",
                found: 2,
                expected: 3,
                ..
            }
        ),
        "{err}"
    );
}
