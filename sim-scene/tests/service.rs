//! The vca-sim-scene service without the bus: Proprio in, chunks, images, masks and health out.

use std::path::Path;

use vca_protocol::msg::{Prompt, PromptKind, PromptPoint, Proprio, Time};
use vca_protocol::rle;
use vca_robot::config::RobotConfig;
use vca_robot::targets::TargetMode;
use vca_sim_scene::expert::MODEL_ID;
use vca_sim_scene::scene::Scene;
use vca_sim_scene::service::{MASK_SOURCE, PromptOutcome, ServiceConfig, SimService};
use vca_sim_scene::task::{TaskKind, TaskSpec, Variant};

fn service_with(targets: TargetMode) -> SimService {
    let cfg = RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"))
        .unwrap();
    let scene = Scene::from_config(&cfg).unwrap();
    let spec = TaskSpec {
        kind: TaskKind::BlockSorting,
        variant: Variant::Basic,
        seed: 1,
    };
    SimService::new(
        scene,
        &spec,
        ServiceConfig {
            chunk_every: 5,
            resolution: Some((320, 240)),
            targets,
        },
    )
}

fn service() -> SimService {
    service_with(TargetMode::Last)
}

fn proprio(s: &SimService, t_obs: u64) -> Proprio {
    Proprio {
        t_obs,
        num_arms: 2,
        joint_positions: s.scene.positions().to_vec(),
        ..Proprio::default()
    }
}

fn click(class: u8, x: f32, y: f32) -> Prompt {
    Prompt {
        header: vca_protocol::msg::Header::new(Time::now(), "head"),
        seq: 1,
        class_id: class,
        kind: PromptKind::Points,
        points: vec![PromptPoint {
            x,
            y,
            positive: true,
        }],
        box_xyxy: [0.0; 4],
    }
}

#[test]
fn a_click_becomes_the_class_mask_and_the_experts_target_and_a_reset_clears_it() {
    let mut s = service();
    // Before any Proprio, prompts are not acted on.
    assert!(matches!(
        s.on_prompt(&click(0, 10.0, 10.0)).0,
        PromptOutcome::Ignored(_)
    ));
    let p = proprio(&s, 100);
    let first = s
        .on_proprio(&p)
        .unwrap()
        .expect("the first Proprio gets a chunk");
    assert_eq!(first.model_id, MODEL_ID);
    assert_eq!(first.t_obs, 100);
    assert_eq!((first.length, first.dim), (50, 14));
    // Idle: every action holds the measured positions.
    for row in first.actions.chunks(14) {
        for (a, q) in row.iter().zip(&p.joint_positions) {
            assert!((f64::from(*a) - q).abs() < 1e-6);
        }
    }
    assert!(
        s.on_proprio(&proprio(&s, 101)).unwrap().is_none(),
        "chunks every 5 ticks"
    );
    assert!(s.on_proprio(&proprio(&s, 105)).unwrap().is_some());

    // Click block 3 in the head image (320x240 here).
    let head = s.camera_names().iter().position(|n| n == "head").unwrap();
    let image = s.image(head, Time::now());
    assert_eq!(
        (image.width, image.height, image.encoding.as_str()),
        (320, 240, "rgb8")
    );
    assert_eq!(image.data.len(), 320 * 240 * 3);
    let mut probe = vca_sim_scene::Frame::new(1, 1);
    let cam = s.scene.world_camera(head).resized(320, 240);
    s.scene.render_with(&cam, &mut probe);
    let (x, y) = probe.click_point(3).unwrap();
    let (outcome, chunk) = s.on_prompt(&click(2, x, y));
    assert_eq!(
        outcome,
        PromptOutcome::Target {
            class: 2,
            instance: 3
        }
    );
    let chunk = chunk.expect("a prompt answers at once");
    // The plan moves: the chunk's last action differs from its first.
    let (a0, a1) = (
        &chunk.actions[..14],
        &chunk.actions[chunk.actions.len() - 14..],
    );
    assert!(a0.iter().zip(a1).any(|(a, b)| (a - b).abs() > 1e-3));
    let masks = s.masks(Time::now());
    assert_eq!(masks.classes.len(), 1);
    let m = &masks.classes[0];
    assert_eq!((m.class_id, m.present), (2, true));
    assert_eq!(rle::area(&m.rle), probe.area_of(3) as u64);
    let health = s.health();
    assert_eq!(health.policy_model_id, MODEL_ID);
    assert_eq!(health.tracker_model_id, MASK_SOURCE);
    assert!(health.fallback.contains("scripted expert"));
    assert_eq!(health.selected_class, 2);

    // A click on the table is not a target.
    let (outcome, _) = s.on_prompt(&click(1, 2.0, 230.0));
    assert!(matches!(outcome, PromptOutcome::Ignored(_)), "{outcome:?}");
    // Reset: the class is gone.
    let reset = Prompt {
        kind: PromptKind::Reset,
        points: vec![],
        ..click(2, 0.0, 0.0)
    };
    assert_eq!(s.on_prompt(&reset).0, PromptOutcome::Reset(2));
    assert!(s.masks(Time::now()).classes.is_empty());
}

/// Three clicks with `[policy] targets = "queue"`: the first drives the expert, the others wait;
/// with the arms following the expert's chunks, each block is sorted in click order, the next
/// starting when the arms rest at home after the one before.
#[test]
fn queued_clicks_are_sorted_one_after_another_in_click_order() {
    let mut s = service_with(TargetMode::Queue);
    s.on_proprio(&proprio(&s, 0)).unwrap();
    let head = s.camera_names().iter().position(|n| n == "head").unwrap();
    let mut probe = vca_sim_scene::Frame::new(1, 1);
    let cam = s.scene.world_camera(head).resized(320, 240);
    s.scene.render_with(&cam, &mut probe);
    let ids: Vec<u16> = s.scene.objects.iter().map(|o| o.id).collect();
    let clicks: Vec<(u16, f32, f32)> = ids
        .iter()
        .filter_map(|&id| probe.click_point(id).map(|(x, y)| (id, x, y)))
        .take(3)
        .collect();
    assert_eq!(clicks.len(), 3, "three clickable blocks in scene 1");
    // Clicked in reverse id order, so that click order is not scene order.
    let order: Vec<u16> = clicks.iter().rev().map(|c| c.0).collect();
    let mut newest = None;
    for (class, &(id, x, y)) in clicks.iter().rev().enumerate() {
        let (outcome, chunk) = s.on_prompt(&click(class as u8, x, y));
        if class == 0 {
            assert_eq!(
                outcome,
                PromptOutcome::Target {
                    class: 0,
                    instance: id
                }
            );
            newest = chunk;
        } else {
            assert_eq!(
                outcome,
                PromptOutcome::Queued {
                    class: class as u8,
                    instance: id,
                    ahead: class
                }
            );
            assert!(chunk.is_none());
        }
    }
    assert_eq!(s.targets(), (Some(0), vec![1, 2]));
    let h = s.health();
    assert_eq!(
        (h.selected_class, h.queued_classes.clone()),
        (0, vec![1, 2])
    );
    // The arms follow the newest chunk exactly, tick by tick (two minutes at 50 Hz at most).
    let mut placed = Vec::new();
    let mut lines = Vec::new();
    for t in 1..6000u64 {
        let c = newest.as_ref().unwrap();
        let row = ((t - c.t_obs) as usize).min(c.length as usize - 1);
        let q: Vec<f64> = c.actions[row * 14..(row + 1) * 14]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let p = Proprio {
            t_obs: t,
            num_arms: 2,
            joint_positions: q,
            ..Proprio::default()
        };
        if let Some(chunk) = s.on_proprio(&p).unwrap() {
            newest = Some(chunk);
        }
        for (e, line) in s.take_events() {
            if let vca_sim_scene::scene::SceneEvent::Released { object, .. } = e {
                assert!(line.contains("at_goal=true"), "{line}");
                placed.push(object);
            }
        }
        lines.extend(s.take_queue_events());
        if placed.len() == 3 && s.targets() == (None, vec![]) {
            break;
        }
    }
    assert_eq!(
        placed, order,
        "sorted in click order; queue events: {lines:?}"
    );
    // The queue's account: each next class started when the one before rested at home.
    let done: Vec<&String> = lines
        .iter()
        .filter(|l| l.starts_with("target_done"))
        .collect();
    assert_eq!(done.len(), 3, "{lines:?}");
    assert!(done[0].contains("class=0 why=Rested next=1"), "{lines:?}");
    assert!(
        done[2].contains("class=2 why=Rested next=none"),
        "{lines:?}"
    );
    assert_eq!(s.targets(), (None, vec![]));
}
