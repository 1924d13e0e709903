//! The paper's tasks in simulation: block sorting and ring placement (the paper's "Tower of
//! Hanoi" without the size order), their visual-shift variants, random scenes from a seed, and
//! the judging of a trial into the paper's categories.
//!
//! Layout (world frame, m; the arms stand at x = 0, y = +-0.35, reaching along +x; the head
//! camera looks back at them from x = 0.9):
//! - block sorting: 4 orange and 4 blue 4 cm cubes at random non-overlapping places in
//!   x 0.33..0.62, y -0.26..0.26 (centres at least 7.5 cm apart), random yaw within +-45 deg;
//!   the orange bin on the left arm's side at (0.42, 0.56), the blue bin on the right arm's side
//!   at (0.42, -0.56), 18 x 18 x 8 cm. A block picked by the arm on the other side than its
//!   bin is handed over.
//! - ring placement: 7 rings of one colour, outer radii 22..40 mm in 3 mm steps (hole 8 mm
//!   smaller, 15 mm high), packed in a cluster around (0.5, 0.04); a rod (radius 8 mm, 12 cm
//!   high, red top) at (0.50, -0.30); one arm (the right) does the task.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::render::TableTexture;
use crate::scene::{
    BIN_ID_BASE, Bin, ColorClass, Object, Place, ROD_ID, Rod, Scene, SceneEvent, Shape,
};

/// Which task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TaskKind {
    /// Sort the clicked block into the bin of its colour (both arms, handover when needed).
    BlockSorting,
    /// Put the clicked ring on the rod (one arm).
    RingPlacement,
}

/// Visual-shift variants of the paper (section "visual shift").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Variant {
    /// The training condition.
    #[default]
    Basic,
    /// Block sorting: one orange block replaced by a black one (sorted as orange).
    BlackBlock,
    /// Ring placement: square rings.
    SquareRings,
    /// Ring placement: orange rings.
    OrangeRings,
    /// A light checkered tablecloth.
    LightChecker,
    /// A dark plaid tablecloth.
    DarkPlaid,
}

impl Variant {
    /// The variants that apply to `kind`, basic first.
    pub fn for_task(kind: TaskKind) -> &'static [Variant] {
        match kind {
            TaskKind::BlockSorting => &[
                Variant::Basic,
                Variant::BlackBlock,
                Variant::LightChecker,
                Variant::DarkPlaid,
            ],
            TaskKind::RingPlacement => &[
                Variant::Basic,
                Variant::SquareRings,
                Variant::OrangeRings,
                Variant::LightChecker,
                Variant::DarkPlaid,
            ],
        }
    }
}

/// One random scene of a task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TaskSpec {
    /// Task.
    pub kind: TaskKind,
    /// Variant.
    pub variant: Variant,
    /// Seed of the placement.
    pub seed: u64,
}

/// A trial's result, in the categories of the paper's tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Outcome {
    /// The intended object ended in its bin / on the rod.
    Success,
    /// The intended object was never held (or was dropped before its goal, outside a handover).
    BadGrasp,
    /// Dropped while passing from one arm to the other.
    HandoverFailure,
    /// Another object was picked first.
    WrongTarget,
    /// Held, but left somewhere other than its goal.
    Misplacement,
    /// A reset trial ([`judge_reset`]): the arms were not back at their waiting pose.
    NotHome,
    /// A reset trial: an object was grasped although the class was reset before the grasp.
    Taken,
}

/// Radius of block centres' exclusion, m.
const BLOCK_SPACING: f64 = 0.075;

fn place_blocks(rng: &mut ChaCha8Rng, n: usize) -> Vec<(f64, f64, f64)> {
    let mut out: Vec<(f64, f64, f64)> = Vec::with_capacity(n);
    while out.len() < n {
        let x = rng.random_range(0.33..0.62);
        let y = rng.random_range(-0.26..0.26);
        if out
            .iter()
            .all(|&(px, py, _)| (px - x).hypot(py - y) >= BLOCK_SPACING)
        {
            let yaw = rng.random_range(-std::f64::consts::FRAC_PI_4..std::f64::consts::FRAC_PI_4);
            out.push((x, y, yaw));
        }
    }
    out
}

fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// Puts `spec`'s objects, bins or rod and tablecloth into `scene` (replacing what was there;
/// the arms stay as they are).
pub fn populate(scene: &mut Scene, spec: &TaskSpec) {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    scene.objects.clear();
    scene.bins.clear();
    scene.rod = None;
    scene.table.texture = match spec.variant {
        Variant::LightChecker => TableTexture::LightChecker,
        Variant::DarkPlaid => TableTexture::DarkPlaid,
        _ => TableTexture::Plain,
    };
    match spec.kind {
        TaskKind::BlockSorting => {
            let half = 0.02;
            for (i, (x, y, yaw)) in place_blocks(&mut rng, 8).into_iter().enumerate() {
                let mut color = if i < 4 {
                    ColorClass::Orange
                } else {
                    ColorClass::Blue
                };
                if spec.variant == Variant::BlackBlock && i == 0 {
                    color = ColorClass::Black;
                }
                scene.objects.push(Object {
                    id: i as u16 + 1,
                    shape: Shape::Block { half },
                    color,
                    pose: pose(x, y, half, yaw),
                    place: Place::Table,
                });
            }
            for (i, (color, y)) in [(ColorClass::Orange, 0.56), (ColorClass::Blue, -0.56)]
                .into_iter()
                .enumerate()
            {
                scene.bins.push(Bin {
                    id: BIN_ID_BASE + i as u16,
                    color,
                    center: [0.42, y],
                    half: nalgebra::Vector3::new(0.09, 0.09, 0.04),
                    wall: 0.01,
                });
            }
        }
        TaskKind::RingPlacement => {
            let color = if spec.variant == Variant::OrangeRings {
                ColorClass::Orange
            } else {
                ColorClass::Green
            };
            let square = spec.variant == Variant::SquareRings;
            let mut radii: Vec<f64> = (0..7).map(|k| 0.022 + 0.003 * f64::from(k)).collect();
            // Shuffle the sizes (Fisher-Yates), then pack them one by one next to the others.
            for i in (1..radii.len()).rev() {
                let j = rng.random_range(0..=i);
                radii.swap(i, j);
            }
            let mut placed: Vec<(f64, f64, f64)> = Vec::new();
            for &r in &radii {
                // Square rings need their corners' clearance.
                let reach = if square {
                    r * std::f64::consts::SQRT_2
                } else {
                    r
                };
                let free = |x: f64, y: f64| {
                    placed
                        .iter()
                        .all(|&(px, py, pr)| (px - x).hypot(py - y) >= pr + reach + 0.012)
                };
                let from_centre = |(x, y): (f64, f64)| (x - 0.5).hypot(y - 0.04);
                let mut best: Option<(f64, f64)> = None;
                for _ in 0..400 {
                    let x = rng.random_range(0.38..0.62);
                    let y = rng.random_range(-0.10..0.18);
                    if free(x, y) && best.is_none_or(|b| from_centre((x, y)) < from_centre(b)) {
                        best = Some((x, y));
                    }
                }
                // No free spot drawn (a full pack of large square rings): the free point of a
                // 4 mm grid nearest the centre, over the same area and then wider ones (the
                // widest always has room for 7 rings; the centre is never reached).
                let (x, y) = best
                    .or_else(|| {
                        [0.0, 0.03, 0.06, 0.2].iter().find_map(|&grow| {
                            grid(0.38 - grow, 0.62 + grow, -0.10 - grow, 0.18 + grow)
                                .filter(|&(x, y)| free(x, y))
                                .min_by(|&a, &b| from_centre(a).total_cmp(&from_centre(b)))
                        })
                    })
                    .unwrap_or((0.5, 0.04));
                placed.push((x, y, reach));
                let height = 0.015;
                let shape = if square {
                    Shape::SquareRing {
                        inner: r - 0.008,
                        outer: r,
                        height,
                    }
                } else {
                    Shape::Ring {
                        inner: r - 0.008,
                        outer: r,
                        height,
                    }
                };
                scene.objects.push(Object {
                    id: scene.objects.len() as u16 + 1,
                    shape,
                    color,
                    pose: pose(x, y, height / 2.0, 0.0),
                    place: Place::Table,
                });
            }
            scene.rod = Some(Rod {
                id: ROD_ID,
                center: [0.50, -0.30],
                radius: 0.008,
                height: 0.12,
            });
        }
    }
}

/// The points of a 4 mm grid over [x0, x1] x [y0, y1], m.
fn grid(x0: f64, x1: f64, y0: f64, y1: f64) -> impl Iterator<Item = (f64, f64)> {
    let (nx, ny) = (((x1 - x0) / 0.004) as usize, ((y1 - y0) / 0.004) as usize);
    (0..=nx)
        .flat_map(move |i| (0..=ny).map(move |j| (x0 + 0.004 * i as f64, y0 + 0.004 * j as f64)))
}

/// A target for a trial of `spec`: an object id chosen from the seed.
pub fn choose_target(scene: &Scene, seed: u64) -> u16 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7a26_e7f1_3c9d_0b55);
    scene.objects[rng.random_range(0..scene.objects.len())].id
}

/// The arm whose base is nearest to world `y` (the arm on that side of the table).
pub fn arm_on_side(scene: &Scene, y: f64) -> usize {
    let mut best = (0, f64::INFINITY);
    for (a, arm) in scene.arms.iter().enumerate() {
        let base = arm.frames(&vec![0.0; arm.joints()])[1].translation.vector;
        let d = (base.y - y).abs();
        if d < best.1 {
            best = (a, d);
        }
    }
    best.0
}

/// Whether object `id` is at its goal in `scene`.
pub fn at_goal(kind: TaskKind, scene: &Scene, id: u16) -> bool {
    let Some(o) = scene.objects.iter().find(|o| o.id == id) else {
        return false;
    };
    match (kind, o.place) {
        (TaskKind::BlockSorting, Place::InBin(b)) => scene.bins[b].color == o.color.bin_class(),
        (TaskKind::RingPlacement, Place::OnRod) => true,
        _ => false,
    }
}

/// Judges a trial: the scene at its end, the target and every event of the trial.
pub fn judge(kind: TaskKind, scene: &Scene, target: u16, events: &[SceneEvent]) -> Outcome {
    if at_goal(kind, scene, target) {
        return Outcome::Success;
    }
    let first = events.iter().find_map(|e| match e {
        SceneEvent::Grasped { arm, object } => Some((*arm, *object)),
        _ => None,
    });
    match first {
        None => Outcome::BadGrasp,
        Some((_, o)) if o != target => Outcome::WrongTarget,
        Some((picker, _)) => {
            let handed = events
                .iter()
                .any(|e| matches!(e, SceneEvent::HandedOver { object, .. } if *object == target));
            let needs_handover = kind == TaskKind::BlockSorting
                && scene
                    .objects
                    .iter()
                    .find(|o| o.id == target)
                    .and_then(|o| scene.bins.iter().find(|b| b.color == o.color.bin_class()))
                    .is_some_and(|b| arm_on_side(scene, b.center[1]) != picker);
            let dropped_on_table = events.iter().any(|e| {
                matches!(e, SceneEvent::Released { object, place: Place::Table, .. } if *object == target)
            });
            if needs_handover && !handed && dropped_on_table {
                Outcome::HandoverFailure
            } else if dropped_on_table && !handed && !needs_handover {
                // Dropped on its way, before any placing: the grasp did not hold.
                Outcome::BadGrasp
            } else {
                Outcome::Misplacement
            }
        }
    }
}

/// Judges a reset trial (the paper's behavioural analysis: a reset before the gripper closes
/// interrupts the task and the arms return to their waiting pose): [`Outcome::Taken`] when
/// any object was grasped, [`Outcome::NotHome`] when the arms are not `home` at the judging,
/// [`Outcome::Success`] otherwise.
pub fn judge_reset(events: &[SceneEvent], home: bool) -> Outcome {
    if SceneEvent::first_grasped(events).is_some() {
        Outcome::Taken
    } else if !home {
        Outcome::NotHome
    } else {
        Outcome::Success
    }
}

/// Judges a trial of a policy that takes no target (vanilla ACT), as the paper does for its
/// baseline: success when any object is at its goal (a block in the bin of its colour, a ring
/// on the rod); otherwise the categories of [`judge`] for the first object grasped (so never
/// [`Outcome::WrongTarget`]: that category does not apply, the paper's '-').
pub fn judge_untargeted(kind: TaskKind, scene: &Scene, events: &[SceneEvent]) -> Outcome {
    if scene.objects.iter().any(|o| at_goal(kind, scene, o.id)) {
        return Outcome::Success;
    }
    match SceneEvent::first_grasped(events) {
        None => Outcome::BadGrasp,
        Some(o) => judge(kind, scene, o, events),
    }
}

impl TaskKind {
    /// Every task.
    pub const ALL: [TaskKind; 2] = [TaskKind::BlockSorting, TaskKind::RingPlacement];

    /// The command-line spelling: `block-sorting`, `ring-placement`.
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::BlockSorting => "block-sorting",
            TaskKind::RingPlacement => "ring-placement",
        }
    }

    /// The task spelled `s` (see [`TaskKind::name`]).
    pub fn parse(s: &str) -> Option<TaskKind> {
        TaskKind::ALL.into_iter().find(|k| k.name() == s)
    }
}

impl Variant {
    /// Every variant.
    pub const ALL: [Variant; 6] = [
        Variant::Basic,
        Variant::BlackBlock,
        Variant::SquareRings,
        Variant::OrangeRings,
        Variant::LightChecker,
        Variant::DarkPlaid,
    ];

    /// The command-line spelling: `basic`, `black-block`, `square-rings`, `orange-rings`,
    /// `light-checker`, `dark-plaid`.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Basic => "basic",
            Variant::BlackBlock => "black-block",
            Variant::SquareRings => "square-rings",
            Variant::OrangeRings => "orange-rings",
            Variant::LightChecker => "light-checker",
            Variant::DarkPlaid => "dark-plaid",
        }
    }

    /// The variant spelled `s` (see [`Variant::name`]).
    pub fn parse(s: &str) -> Option<Variant> {
        Variant::ALL.into_iter().find(|v| v.name() == s)
    }
}

impl Outcome {
    /// The category's name in the paper's tables (`success`, `bad grasp`, `handover failure`,
    /// `wrong target`, `misplacement`; and the reset trials' `not home`, `taken`).
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::BadGrasp => "bad grasp",
            Outcome::HandoverFailure => "handover failure",
            Outcome::WrongTarget => "wrong target",
            Outcome::Misplacement => "misplacement",
            Outcome::NotHome => "not home",
            Outcome::Taken => "taken",
        }
    }

    /// Every category, success first.
    pub const ALL: [Outcome; 7] = [
        Outcome::Success,
        Outcome::BadGrasp,
        Outcome::HandoverFailure,
        Outcome::WrongTarget,
        Outcome::Misplacement,
        Outcome::NotHome,
        Outcome::Taken,
    ];

    /// The category named `s` (see [`Outcome::name`]).
    pub fn parse(s: &str) -> Option<Outcome> {
        Outcome::ALL.into_iter().find(|o| o.name() == s)
    }
}
