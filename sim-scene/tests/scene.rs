//! Scene unit tests: the arm chain against vca-robot's kinematics, rendering and masks against
//! the camera projection, the grasp and release rules, task generation and judging.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use vca_robot::config::RobotConfig;
use vca_sim_scene::Frame;
use vca_sim_scene::arm::TCP_OFFSET;
use vca_sim_scene::render::TableTexture;
use vca_sim_scene::scene::grasp::{self, GraspTolerance};
use vca_sim_scene::scene::{Bin, ColorClass, Object, Place, Rod, Scene, SceneEvent, Shape};
use vca_sim_scene::task::{self, Outcome, TaskKind, TaskSpec, Variant};

fn scene() -> Scene {
    let cfg = RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"))
        .unwrap();
    Scene::from_config(&cfg).unwrap()
}

fn block(id: u16, x: f64, y: f64, yaw: f64) -> Object {
    Object {
        id,
        shape: Shape::Block { half: 0.02 },
        color: ColorClass::Orange,
        pose: Isometry3::from_parts(
            Translation3::new(x, y, 0.02),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        ),
        place: Place::Table,
    }
}

#[test]
fn the_drawn_chain_ends_at_rt_cores_tool_frame() {
    let s = scene();
    for arm in &s.arms {
        let q = [0.3, -1.7, 1.9, -1.2, -1.4, 0.6];
        let last = *arm.frames(&q).last().unwrap();
        let tool = arm.tool(&q);
        assert!((last.translation.vector - tool.translation.vector).norm() < 1e-12);
        assert!(last.rotation.angle_to(&tool.rotation) < 1e-12);
        let tcp = arm.tcp(&q);
        let along = tool.rotation * Vector3::z() * TCP_OFFSET;
        assert!((tcp.translation.vector - tool.translation.vector - along).norm() < 1e-12);
    }
}

#[test]
fn a_rendered_mask_lies_where_the_object_projects_and_the_nearer_object_wins() {
    let mut s = scene();
    s.objects = vec![block(1, 0.45, 0.1, 0.3), block(2, 0.60, -0.15, 0.0)];
    let head = s.camera_index("head").unwrap();
    let cam = s.world_camera(head);
    let mut f = Frame::new(1, 1);
    s.render(head, &mut f);
    assert_eq!((f.width, f.height), (640, 480));
    for o in &s.objects {
        // The top face's centre is visible from the head camera (it looks down).
        let top = o.center() + Vector3::z() * 0.019;
        let p = cam.project(&top).unwrap();
        assert_eq!(
            f.id_at(p.x as f32, p.y as f32),
            Some(o.id),
            "object {}",
            o.id
        );
        // The mask is compact around the projection: a 4 cm block at about 1 m is some
        // hundreds of pixels, all within 40 px of its centre's projection.
        let area = f.area_of(o.id);
        assert!((100..3000).contains(&area), "area {area}");
        let mask = f.mask_of(o.id);
        for (i, &m) in mask.iter().enumerate() {
            if m == 1 {
                let (x, y) = ((i % 640) as f64 + 0.5, (i / 640) as f64 + 0.5);
                assert!(
                    (x - p.x).hypot(y - p.y) < 40.0,
                    "pixel ({x}, {y}) far from {p}"
                );
            }
        }
        let (cx, cy) = f.click_point(o.id).unwrap();
        assert_eq!(f.id_at(cx, cy), Some(o.id));
    }
    // Put block 2 right behind block 1 as seen from the camera: it is (partly) hidden.
    let alone = f.area_of(1);
    let c = cam.pose.translation.vector;
    let b1 = s.objects[0].center().coords;
    let behind = b1 + (b1 - c).normalize() * 0.12;
    s.objects[1].pose.translation.vector = Vector3::new(behind.x, behind.y, 0.02);
    s.render(head, &mut f);
    assert_eq!(f.area_of(1), alone, "the nearer block keeps its pixels");
    let hidden = f.area_of(2);
    assert!(
        hidden < alone,
        "the farther block shows {hidden} px, the nearer {alone}"
    );
    // The background and table are not task objects.
    assert_eq!(f.id_at(0.5, 0.5).map(|i| i >= 100 || i == 0), Some(true));
    assert_eq!(f.id_at(-1.0, 3.0), None);
}

#[test]
fn every_table_texture_renders_differently() {
    let mut s = scene();
    let head = s.camera_index("head").unwrap();
    let mut images = Vec::new();
    for t in [
        TableTexture::Plain,
        TableTexture::LightChecker,
        TableTexture::DarkPlaid,
    ] {
        s.table.texture = t;
        let mut f = Frame::new(1, 1);
        s.render(head, &mut f);
        images.push(f.rgb);
    }
    assert_ne!(images[0], images[1]);
    assert_ne!(images[1], images[2]);
    // Dark plaid is darker than the light checker on average.
    let mean = |v: &Vec<u8>| v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
    assert!(mean(&images[2]) < mean(&images[1]));
}

fn top_down_tcp(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    // Tool z down, fingers closing along world y.
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, std::f64::consts::PI),
    )
}

#[test]
fn a_closing_gripper_takes_only_an_object_between_its_fingers() {
    let tol = GraspTolerance::default();
    let b = block(1, 0.5, 0.0, 0.0);
    let tcp = top_down_tcp(0.5, 0.0, 0.02);
    assert!((grasp::width_across(&tcp, &b) - 0.04).abs() < 1e-9);
    // Closing past the 4 cm width, centred: taken.
    assert!(grasp::takes(&tcp, 0.042, 0.038, &b, &tol));
    // Opening, or not yet at the width: not taken.
    assert!(!grasp::takes(&tcp, 0.038, 0.042, &b, &tol));
    assert!(!grasp::takes(&tcp, 0.09, 0.08, &b, &tol));
    // Off to the side beyond the play, too high, or beside the fingers: not taken.
    for off in [
        top_down_tcp(0.5, 0.05, 0.02),
        top_down_tcp(0.5, 0.0, 0.06),
        top_down_tcp(0.53, 0.0, 0.02),
    ] {
        assert!(!grasp::takes(&off, 0.042, 0.038, &b, &tol), "{off}");
    }
    // A block turned by 45 deg is wider across the fingers (its diagonal).
    let turned = block(1, 0.5, 0.0, std::f64::consts::FRAC_PI_4);
    assert!((grasp::width_across(&tcp, &turned) - 0.04 * 2f64.sqrt()).abs() < 1e-9);
    assert!(!grasp::takes(&tcp, 0.042, 0.038, &turned, &tol));
    assert!(grasp::releases(0.06, 0.04, &tol));
    assert!(!grasp::releases(0.045, 0.04, &tol));
}

#[test]
fn a_released_object_lands_in_the_bin_below_on_the_rod_or_on_the_table() {
    let bin = Bin {
        id: 100,
        color: ColorClass::Orange,
        center: [0.4, 0.5],
        half: Vector3::new(0.09, 0.09, 0.04),
        wall: 0.01,
    };
    let rod = Rod {
        id: 120,
        center: [0.5, -0.3],
        radius: 0.008,
        height: 0.12,
    };
    let mut b = block(1, 0.42, 0.47, 0.2);
    b.pose.translation.z = 0.2;
    let (place, pose) = grasp::landing(&b, &[bin], Some(&rod));
    assert_eq!(place, Place::InBin(0));
    assert!((pose.translation.z - (0.01 + 0.02)).abs() < 1e-12);
    b.pose.translation.vector = Vector3::new(0.3, 0.0, 0.3);
    let (place, pose) = grasp::landing(&b, &[bin], Some(&rod));
    assert_eq!(place, Place::Table);
    assert!((pose.translation.z - 0.02).abs() < 1e-12);
    assert!((pose.rotation.euler_angles().2 - 0.2).abs() < 1e-9);
    // A ring (hole radius 15 mm) over the rod within its play threads onto it; a block does
    // not, and a ring too far off does not either.
    let mut ring = Object {
        id: 2,
        shape: Shape::Ring {
            inner: 0.015,
            outer: 0.023,
            height: 0.015,
        },
        color: ColorClass::Green,
        pose: Isometry3::translation(0.503, -0.302, 0.2),
        place: Place::Held(1),
    };
    assert_eq!(grasp::landing(&ring, &[bin], Some(&rod)).0, Place::OnRod);
    ring.pose.translation.x = 0.515;
    assert_eq!(grasp::landing(&ring, &[bin], Some(&rod)).0, Place::Table);
    b.pose.translation.vector = Vector3::new(0.5, -0.3, 0.2);
    assert_eq!(grasp::landing(&b, &[bin], Some(&rod)).0, Place::Table);
}

/// Joint angles putting arm `a`'s TCP at `tcp`.
fn ik(s: &Scene, a: usize, tcp: &Isometry3<f64>) -> Vec<f64> {
    let arm = &s.arms[a];
    let tool = tcp * Isometry3::translation(0.0, 0.0, -TCP_OFFSET);
    let h = std::f64::consts::FRAC_PI_2;
    let seeds = [
        arm.home[..6].to_vec(),
        vec![0.0, -1.0, 1.5, -0.5, h, 0.0],
        vec![0.0, -1.0, 1.5, -0.5, -h, 0.0],
    ];
    for seed in seeds {
        let sol = arm.kinematics.inverse(&tool, &seed, &Default::default());
        if sol.converged {
            return sol.q[..6].to_vec();
        }
    }
    panic!("arm {a} cannot reach {tcp}");
}

#[test]
fn the_scene_grasps_carries_hands_over_and_releases() {
    let mut s = scene();
    s.objects = vec![block(1, 0.45, 0.15, 0.0)];
    s.bins = vec![Bin {
        id: 100,
        color: ColorClass::Orange,
        center: [0.42, -0.5],
        half: Vector3::new(0.09, 0.09, 0.04),
        wall: 0.01,
    }];
    let home = s.positions().to_vec();
    let mut pos = home.clone();
    let set_arm = |pos: &mut Vec<f64>, a: usize, q: &[f64], g: f64| {
        pos[a * 7..a * 7 + 6].copy_from_slice(q);
        pos[a * 7 + 6] = g;
    };
    // Left arm (0) over the block, open, then closing in small steps (as the drive does).
    let grip = ik(&s, 0, &top_down_tcp(0.45, 0.15, 0.02));
    set_arm(&mut pos, 0, &grip, 1.0);
    s.set_positions(&pos).unwrap();
    let mut g = 1.0;
    while g > 0.0 {
        g = (g - 0.04f64).max(0.0);
        set_arm(&mut pos, 0, &grip, g);
        s.set_positions(&pos).unwrap();
    }
    assert_eq!(
        s.take_events(),
        vec![SceneEvent::Grasped { arm: 0, object: 1 }]
    );
    assert_eq!(s.objects[0].place, Place::Held(0));
    assert!(
        (s.drawn_gap(0) - 0.04).abs() < 1e-9,
        "the fingers rest on the block"
    );
    // Carried: lift by 20 cm.
    let up = ik(&s, 0, &top_down_tcp(0.45, 0.15, 0.22));
    set_arm(&mut pos, 0, &up, 0.0);
    s.set_positions(&pos).unwrap();
    assert!((s.objects[0].center().z - 0.22).abs() < 1e-6);
    // The right arm closes on it from the side at the same point: handover.
    let side = Isometry3::from_parts(
        Translation3::new(0.45, 0.15, 0.22),
        UnitQuaternion::face_towards(&Vector3::y(), &Vector3::z()),
    );
    let take = ik(&s, 1, &side);
    let mut g = 1.0;
    while g > 0.0 {
        g = (g - 0.04f64).max(0.0);
        set_arm(&mut pos, 1, &take, g);
        s.set_positions(&pos).unwrap();
    }
    assert_eq!(
        s.take_events(),
        vec![SceneEvent::HandedOver {
            from: 0,
            to: 1,
            object: 1
        }]
    );
    // The giver opens: nothing happens to the object.
    set_arm(&mut pos, 0, &up, 1.0);
    s.set_positions(&pos).unwrap();
    assert!(s.take_events().is_empty());
    assert_eq!(s.objects[0].place, Place::Held(1));
    // The taker carries it over the bin and opens: it lands in the bin.
    let over = Isometry3::from_parts(Translation3::new(0.42, -0.5, 0.2), side.rotation);
    let q = ik(&s, 1, &over);
    set_arm(&mut pos, 1, &q, 0.0);
    s.set_positions(&pos).unwrap();
    set_arm(&mut pos, 1, &q, 1.0);
    s.set_positions(&pos).unwrap();
    assert_eq!(
        s.take_events(),
        vec![SceneEvent::Released {
            arm: 1,
            object: 1,
            place: Place::InBin(0)
        }]
    );
}

#[test]
fn tasks_are_seeded_and_laid_out_as_the_paper_describes() {
    let mut a = scene();
    let mut b = scene();
    let spec = TaskSpec {
        kind: TaskKind::BlockSorting,
        variant: Variant::Basic,
        seed: 42,
    };
    task::populate(&mut a, &spec);
    task::populate(&mut b, &spec);
    assert_eq!(a.objects, b.objects, "same seed, same scene");
    task::populate(&mut b, &TaskSpec { seed: 43, ..spec });
    assert_ne!(a.objects, b.objects);
    let count = |c: ColorClass| a.objects.iter().filter(|o| o.color == c).count();
    assert_eq!((count(ColorClass::Orange), count(ColorClass::Blue)), (4, 4));
    assert_eq!(a.bins.len(), 2);
    for (i, o) in a.objects.iter().enumerate() {
        for p in &a.objects[i + 1..] {
            let d = (o.center() - p.center()).norm();
            assert!(d >= 0.075, "blocks {} and {} overlap ({d} m)", o.id, p.id);
        }
    }
    task::populate(
        &mut a,
        &TaskSpec {
            variant: Variant::BlackBlock,
            ..spec
        },
    );
    assert_eq!(
        a.objects
            .iter()
            .filter(|o| o.color == ColorClass::Black)
            .count(),
        1
    );
    let rings = TaskSpec {
        kind: TaskKind::RingPlacement,
        variant: Variant::SquareRings,
        seed: 5,
    };
    task::populate(&mut a, &rings);
    assert_eq!(a.objects.len(), 7);
    assert!(a.rod.is_some());
    let mut sizes: Vec<f64> = a
        .objects
        .iter()
        .map(|o| match o.shape {
            Shape::SquareRing { outer, .. } => outer,
            s => panic!("not a square ring: {s:?}"),
        })
        .collect();
    sizes.sort_by(f64::total_cmp);
    sizes.dedup();
    assert_eq!(sizes.len(), 7, "seven different sizes");
    task::populate(
        &mut a,
        &TaskSpec {
            variant: Variant::DarkPlaid,
            ..rings
        },
    );
    assert_eq!(a.table.texture, TableTexture::DarkPlaid);
}

/// Every ring pack (both shapes) leaves the packing's 12 mm between the rings' outlines
/// (a square ring's circumscribed circle): seeds 1043, 1070 and 1087 once put the last square
/// ring on top of the first (no free spot drawn), and the expert's fingers then took both.
#[test]
fn rings_are_packed_without_overlap_on_every_seed() {
    let mut s = scene();
    for variant in [Variant::Basic, Variant::SquareRings] {
        for seed in (0..1500).chain([1043, 1070, 1087]) {
            task::populate(
                &mut s,
                &TaskSpec {
                    kind: TaskKind::RingPlacement,
                    variant,
                    seed,
                },
            );
            let reach = |o: &Object| match o.shape {
                Shape::SquareRing { outer, .. } => outer * std::f64::consts::SQRT_2,
                Shape::Ring { outer, .. } => outer,
                s => panic!("not a ring: {s:?}"),
            };
            for (i, o) in s.objects.iter().enumerate() {
                for p in &s.objects[i + 1..] {
                    let d = (o.center() - p.center()).xy().norm();
                    assert!(
                        d >= reach(o) + reach(p) + 0.012 - 1e-9,
                        "{variant:?} seed {seed}: rings {} and {} are {d:.4} m apart",
                        o.id,
                        p.id
                    );
                }
            }
        }
    }
}

#[test]
fn trials_are_judged_in_the_papers_categories() {
    let mut s = scene();
    task::populate(
        &mut s,
        &TaskSpec {
            kind: TaskKind::BlockSorting,
            variant: Variant::Basic,
            seed: 9,
        },
    );
    let kind = TaskKind::BlockSorting;
    // A target whose bin is on the other arm's side (a handover is needed).
    let t = s
        .objects
        .iter()
        .find(|o| {
            let bin = s
                .bins
                .iter()
                .find(|b| b.color == o.color.bin_class())
                .unwrap();
            task::arm_on_side(&s, o.center().y) != task::arm_on_side(&s, bin.center[1])
        })
        .unwrap()
        .id;
    let picker = task::arm_on_side(&s, s.objects[usize::from(t) - 1].center().y);
    let other = if t == 1 { 2 } else { 1 };
    assert_eq!(task::judge(kind, &s, t, &[]), Outcome::BadGrasp);
    let wrong = [SceneEvent::Grasped {
        arm: picker,
        object: other,
    }];
    assert_eq!(task::judge(kind, &s, t, &wrong), Outcome::WrongTarget);
    let dropped = [
        SceneEvent::Grasped {
            arm: picker,
            object: t,
        },
        SceneEvent::Released {
            arm: picker,
            object: t,
            place: Place::Table,
        },
    ];
    assert_eq!(task::judge(kind, &s, t, &dropped), Outcome::HandoverFailure);
    let misplaced = [
        SceneEvent::Grasped {
            arm: picker,
            object: t,
        },
        SceneEvent::HandedOver {
            from: picker,
            to: 1 - picker,
            object: t,
        },
        SceneEvent::Released {
            arm: 1 - picker,
            object: t,
            place: Place::Table,
        },
    ];
    assert_eq!(task::judge(kind, &s, t, &misplaced), Outcome::Misplacement);
    // In its bin: success, whatever the events.
    let i = usize::from(t) - 1;
    let bin = s
        .bins
        .iter()
        .position(|b| b.color == s.objects[i].color.bin_class())
        .unwrap();
    s.objects[i].place = Place::InBin(bin);
    assert_eq!(task::judge(kind, &s, t, &misplaced), Outcome::Success);
    // In the wrong bin: a misplacement.
    s.objects[i].place = Place::InBin(1 - bin);
    assert_eq!(task::judge(kind, &s, t, &misplaced), Outcome::Misplacement);
    // A reset trial: any grasp is a taken object, home or not; without one, home decides.
    assert_eq!(task::judge_reset(&wrong, true), Outcome::Taken);
    assert_eq!(task::judge_reset(&dropped, false), Outcome::Taken);
    assert_eq!(task::judge_reset(&[], false), Outcome::NotHome);
    assert_eq!(task::judge_reset(&[], true), Outcome::Success);
}
