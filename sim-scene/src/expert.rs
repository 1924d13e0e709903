//! The scripted expert: the demonstrator for data collection in simulation and the demo's
//! policy when no trained checkpoint is given. It is **not a learned policy**: it reads the
//! simulator's ground truth (the clicked instance's id from its mask, the objects' poses) and
//! plans with rt-core's inverse kinematics. Everything it publishes says so ([`MODEL_ID`]).
//!
//! Behaviour, as the paper's operators demonstrate it:
//! - before any prompt it waits, holding where the arms are (idle chunks);
//! - on a prompt it plans a pick and place of the clicked object: the arm on the object's side
//!   picks it from above; if the goal (the bin of its colour, or the rod) is on the other arm's
//!   side the object is handed over in the air (the receiving gripper closes from the side, the
//!   giving one opens); then the placing arm drops it over the goal and both return home;
//! - on a reset it lifts whatever arm is low, returns home and waits again (an object being
//!   carried is let go of at home: the reset cancels the task);
//! - a prompt while an object is held is queued and planned when the current plan ends.
//!
//! **Handover flag**: its chunks carry `ActionChunk::handover` during the handover phase only
//! ([`Expert::handover`]): from the joint move that brings both arms to the handover point until
//! the giving arm has let go and lifted away. rt-core then keeps the wrists and tools at the
//! smaller handover distance instead of the normal one (and every other limit as always), so the
//! arms can meet; outside the phase the normal distance applies.
//!
//! The plan is a joint-space trajectory at the policy rate, built from segments: straight
//! Cartesian lines (approach, descend, lift: IK per row, seeded by the previous row) and joint
//! interpolations (large moves), each with a minimum-jerk time law and a duration chosen so no
//! joint exceeds [`ExpertConfig::joint_speed`]. Once the picking gripper has taken the object,
//! the rest of the plan is recomputed from the object's real pose in the hand. Chunks are
//! windows of the trajectory: action `i` of a chunk for `t_obs` is the plan's row for tick
//! `t_obs + i` (past the end: its last row).

use std::f64::consts::FRAC_PI_2;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use vca_robot::kinematics::IkSettings;

use crate::arm::TCP_OFFSET;
use crate::scene::{Place, Scene};
use crate::task::{TaskKind, arm_on_side};

/// The model id on every chunk and WorkerHealth report of the expert.
pub const MODEL_ID: &str = "scripted-expert";

/// Why a prompt could not be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExpertError {
    /// The clicked instance is not a graspable object (table, bin, arm, background).
    #[error("instance {0} is not a graspable object")]
    NotAnObject(u16),
    /// The object is already at its goal or held.
    #[error("object {0} is not on the table")]
    NotOnTable(u16),
    /// The task has no goal for the object (no bin of its colour, no rod).
    #[error("no goal for object {0}")]
    NoGoal(u16),
    /// A waypoint the arm cannot reach.
    #[error("arm {arm} cannot reach the {what} waypoint (IK error {error_m:.4} m)")]
    Unreachable {
        /// Arm index.
        arm: usize,
        /// Which waypoint.
        what: &'static str,
        /// Remaining position error, m.
        error_m: f64,
    },
}

/// Settings of the expert.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpertConfig {
    /// Actions per chunk.
    pub chunk_len: usize,
    /// Policy rate, Hz (rows per second of the plan).
    pub policy_hz: f64,
    /// Fastest joint speed a plan uses, rad/s (rt-core's limits are higher).
    pub joint_speed: f64,
    /// Fastest tool speed on straight lines, m/s.
    pub line_speed: f64,
    /// Time for a gripper to open or close, s.
    pub gripper_time: f64,
    /// Height of the approach above the grasp, m.
    pub approach: f64,
    /// Where the block is handed over (world, m): the object's centre.
    pub handover_point: [f64; 3],
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig {
            chunk_len: 50,
            policy_hz: 50.0,
            joint_speed: 0.7,
            line_speed: 0.2,
            gripper_time: 0.6,
            approach: 0.10,
            handover_point: [0.46, 0.0, 0.26],
        }
    }
}

/// What the expert is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Waiting for a prompt (holding).
    Idle,
    /// Picking and placing object `0`.
    Task(u16),
    /// Returning home after a reset.
    Homing,
}

/// The scripted expert (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct Expert {
    config: ExpertConfig,
    kind: TaskKind,
    mode: Mode,
    /// Plan rows (scene layout: per arm joints then gripper), first for tick `start`.
    rows: Vec<Vec<f64>>,
    start: u64,
    /// Row index where the plan after the grasp begins (recomputed once the object is held).
    replan_from: Option<usize>,
    /// Arm that picks and arm that places in the current task.
    arms_used: (usize, usize),
    queued: Option<u16>,
    /// What to hold when no plan covers a tick.
    hold: Vec<f64>,
    /// Rows `[begin, end)` of the plan that are the handover phase, if the plan has one.
    handover_rows: Option<Span>,
    ik: IkSettings,
}

/// Rows `[begin, end)` of a plan.
type Span = (usize, usize);

/// Policy ticks a chunk's handover flag leads the handover phase: a chunk is flagged when the
/// phase begins within this many ticks of its observation, so the flag is at rt-core (chunks
/// come every few ticks, a few ticks late) when the first flagged row is executed.
pub const HANDOVER_LEAD_TICKS: u64 = 10;

/// Minimum-jerk time law on [0, 1].
fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// The top-down tool-centre-point orientation with the fingers closing along world direction
/// angle `phi` (rad, about z): tool z down, tool y at `phi`.
fn top_down(phi: f64) -> UnitQuaternion<f64> {
    let y = Vector3::new(phi.cos(), phi.sin(), 0.0);
    let z = -Vector3::z();
    let x = y.cross(&z);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

/// A side orientation: tool z horizontal along `+y` (`s = 1`) or `-y` (`s = -1`), fingers
/// closing vertically.
fn side_on(s: f64) -> UnitQuaternion<f64> {
    let z = Vector3::new(0.0, s, 0.0);
    let y = Vector3::z();
    let x = y.cross(&z);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

/// The largest joint change between two joint vectors, rad.
fn joint_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn tcp_pose(p: Point3<f64>, r: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(p.coords), r)
}

/// Plans rows for one arm or both, appended to a growing trajectory.
struct Builder<'a> {
    scene: &'a Scene,
    config: &'a ExpertConfig,
    ik: &'a IkSettings,
    rows: Vec<Vec<f64>>,
    /// Rows `[begin, end)` of the handover phase, once planned.
    handover: Option<Span>,
}

impl Builder<'_> {
    fn last(&self) -> &Vec<f64> {
        self.rows.last().expect("a builder starts with one row")
    }

    fn offset(&self, a: usize) -> usize {
        self.scene.arms[..a].iter().map(|x| x.joints() + 1).sum()
    }

    fn joints(&self, a: usize) -> Vec<f64> {
        let o = self.offset(a);
        self.last()[o..o + self.scene.arms[a].joints()].to_vec()
    }

    fn tcp(&self, a: usize) -> Isometry3<f64> {
        self.scene.arms[a].tcp(&self.joints(a))
    }

    /// Joints of arm `a` for TCP pose `tcp`: the IK from `seed` (continuity), else from the home
    /// pose panned towards the goal and generic postures. `thorough`: every start is tried and
    /// the converged solution nearest `seed` is taken (for the goal of a joint move, where the
    /// IK from the seed alone may land on a far branch); otherwise the first converged one
    /// (rows of a straight line, each seeded by the previous).
    fn solve(
        &self,
        a: usize,
        tcp: &Isometry3<f64>,
        seed: &[f64],
        what: &'static str,
        thorough: bool,
    ) -> Result<Vec<f64>, ExpertError> {
        let arm = &self.scene.arms[a];
        let n = arm.joints();
        let tool = tcp * Isometry3::translation(0.0, 0.0, -TCP_OFFSET);
        // Seeds: the given one (continuity), then the home pose panned towards the goal (a
        // top-down posture of the same elbow-up family).
        let home = &arm.home[..n];
        let base = arm.frames(&vec![0.0; n])[1].translation.vector;
        let home_tcp = arm.tcp(home).translation.vector - base;
        let goal = tcp.translation.vector - base;
        let pan = goal.y.atan2(goal.x) - home_tcp.y.atan2(home_tcp.x);
        let mut panned = home.to_vec();
        panned[0] += pan;
        let mut best: (f64, Vec<f64>) = (f64::INFINITY, seed.to_vec());
        // Last, generic postures of the UR family (elbow up, wrist either way).
        let generic = [
            [0.0, -1.0, 1.5, -0.5, FRAC_PI_2, 0.0],
            [0.0, -1.0, 1.5, -0.5, -FRAC_PI_2, 0.0],
            [0.0, -1.5, 1.5, 0.0, FRAC_PI_2, 0.0],
        ];
        // Thorough only: the seed with a wrist turned a quarter either way (the IK from the
        // seed alone tends to stay on the seed's wrist branch or jump to a far one).
        let turned: Vec<Vec<f64>> = if thorough && n >= 5 {
            [(n - 3, 1.0), (n - 3, -1.0), (n - 2, 1.0), (n - 2, -1.0)]
                .iter()
                .map(|&(j, sgn)| {
                    let mut q = seed.to_vec();
                    q[j] += sgn * FRAC_PI_2;
                    q
                })
                .collect()
        } else {
            Vec::new()
        };
        let starts = [seed.to_vec(), panned, home.to_vec()]
            .into_iter()
            .chain(turned)
            .chain(generic.iter().map(|g| g[..n.min(6)].to_vec()));
        // Thorough: every start, and the converged solution nearest the seed.
        let mut nearest: Option<(f64, Vec<f64>)> = None;
        for start in starts {
            if start.len() != n {
                continue;
            }
            let mut q = start;
            for _ in 0..4 {
                let s = arm.kinematics.inverse(&tool, &q, self.ik);
                q = s.q[..n].to_vec();
                let err = s.position_error.max(s.rotation_error * 0.1);
                if s.converged {
                    if !thorough {
                        return Ok(q);
                    }
                    let d = joint_distance(&q, seed);
                    if nearest.as_ref().is_none_or(|(nd, _)| d < *nd) {
                        nearest = Some((d, q.clone()));
                    }
                    break;
                }
                if err < best.0 {
                    best = (err, q.clone());
                }
            }
        }
        if let Some((_, q)) = nearest {
            return Ok(q);
        }
        if best.0 < 1e-3 {
            return Ok(best.1);
        }
        Err(ExpertError::Unreachable {
            arm: a,
            what,
            error_m: best.0,
        })
    }

    /// Of `candidates` (TCP poses the task accepts equally), the one the arm reaches with the
    /// smallest joint motion from `seed` (the largest joint change, which sets a joint move's
    /// duration), with its joints. Taking the first reachable one instead let the IK pick a far
    /// branch (a wrist turned by more than pi) when a nearer one existed: plans of 50 s
    /// instead of 25 s, swinging the wrists through the other arm's space.
    fn solve_nearest(
        &self,
        a: usize,
        candidates: &[Isometry3<f64>],
        seed: &[f64],
        what: &'static str,
    ) -> Result<(Isometry3<f64>, Vec<f64>), ExpertError> {
        let mut last = None;
        let mut best: Option<(f64, Isometry3<f64>, Vec<f64>)> = None;
        for c in candidates {
            match self.solve(a, c, seed, what, true) {
                Ok(q) => {
                    let d = joint_distance(&q, seed);
                    if best.as_ref().is_none_or(|(bd, _, _)| d < *bd) {
                        best = Some((d, *c, q));
                    }
                }
                Err(e) => last = Some(e),
            }
        }
        if let Some((_, c, q)) = best {
            return Ok((c, q));
        }
        Err(last.unwrap_or(ExpertError::Unreachable {
            arm: a,
            what,
            error_m: f64::INFINITY,
        }))
    }

    fn rows_for(&self, seconds: f64) -> usize {
        ((seconds * self.config.policy_hz).ceil() as usize).max(1)
    }

    /// Holds still for `seconds`.
    fn wait(&mut self, seconds: f64) {
        let row = self.last().clone();
        for _ in 0..self.rows_for(seconds) {
            self.rows.push(row.clone());
        }
    }

    /// Moves the grippers in `grips` (arm, opening) over the gripper time.
    fn grip(&mut self, grips: &[(usize, f64)]) {
        let from = self.last().clone();
        let n = self.rows_for(self.config.gripper_time);
        for k in 1..=n {
            let s = min_jerk(k as f64 / n as f64);
            let mut row = from.clone();
            for &(a, g) in grips {
                let i = self.offset(a) + self.scene.arms[a].joints();
                row[i] = from[i] + (g - from[i]) * s;
            }
            self.rows.push(row);
        }
    }

    /// Moves arms in joint space to the given joint targets (arm, joints, optional gripper).
    fn joint_move(&mut self, goals: &[(usize, Vec<f64>, Option<f64>)]) {
        let from = self.last().clone();
        let mut to = from.clone();
        for (a, q, g) in goals {
            let o = self.offset(*a);
            to[o..o + q.len()].copy_from_slice(q);
            if let Some(g) = g {
                to[o + q.len()] = *g;
            }
        }
        let dmax = from
            .iter()
            .zip(&to)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // Minimum jerk peaks at 1.875 times the mean speed.
        let t = (1.875 * dmax / self.config.joint_speed).max(0.3);
        let n = self.rows_for(t);
        for k in 1..=n {
            let s = min_jerk(k as f64 / n as f64);
            self.rows
                .push(from.iter().zip(&to).map(|(a, b)| a + (b - a) * s).collect());
        }
    }

    /// Moves arms' tool centre points along straight lines (arm, goal TCP pose); the others
    /// hold.
    fn line(
        &mut self,
        goals: &[(usize, Isometry3<f64>)],
        what: &'static str,
    ) -> Result<(), ExpertError> {
        let from = self.last().clone();
        let starts: Vec<Isometry3<f64>> = goals.iter().map(|(a, _)| self.tcp(*a)).collect();
        let mut t: f64 = 0.3;
        for ((_, g), s) in goals.iter().zip(&starts) {
            let d = (g.translation.vector - s.translation.vector).norm();
            let ang = s.rotation.angle_to(&g.rotation);
            t = t
                .max(1.875 * d / self.config.line_speed)
                .max(1.875 * ang / 1.0);
        }
        // Lengthen until no joint is faster than the joint speed.
        for _attempt in 0..5 {
            let n = self.rows_for(t);
            let mut out = Vec::with_capacity(n);
            let mut prev = from.clone();
            let mut fastest: f64 = 0.0;
            for k in 1..=n {
                let s = min_jerk(k as f64 / n as f64);
                let mut row = prev.clone();
                for ((a, g), st) in goals.iter().zip(&starts) {
                    let p = st.translation.vector.lerp(&g.translation.vector, s);
                    let r = st.rotation.slerp(&g.rotation, s);
                    let o = self.offset(*a);
                    let nj = self.scene.arms[*a].joints();
                    let q = self.solve(
                        *a,
                        &tcp_pose(Point3::from(p), r),
                        &prev[o..o + nj],
                        what,
                        false,
                    )?;
                    row[o..o + nj].copy_from_slice(&q);
                }
                fastest = prev
                    .iter()
                    .zip(&row)
                    .map(|(a, b)| (a - b).abs() * self.config.policy_hz)
                    .fold(fastest, f64::max);
                out.push(row.clone());
                prev = row;
            }
            if fastest <= self.config.joint_speed * 1.5 || _attempt == 4 {
                self.rows.extend(out);
                return Ok(());
            }
            t *= fastest / self.config.joint_speed;
        }
        Ok(())
    }
}

impl Expert {
    /// An expert for `kind` in `scene`, holding the scene's current positions.
    pub fn new(config: ExpertConfig, kind: TaskKind, scene: &Scene) -> Self {
        Expert {
            config,
            kind,
            mode: Mode::Idle,
            rows: Vec::new(),
            start: 0,
            replan_from: None,
            arms_used: (0, 0),
            queued: None,
            hold: scene.positions().to_vec(),
            handover_rows: None,
            ik: IkSettings {
                max_iterations: 60,
                ..IkSettings::default()
            },
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ExpertConfig {
        &self.config
    }

    /// What it is doing.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The task kind.
    pub fn task(&self) -> TaskKind {
        self.kind
    }

    /// Sets the task kind (after the scene was repopulated).
    pub fn set_task(&mut self, kind: TaskKind) {
        self.kind = kind;
    }

    /// The plan's row for policy tick `t`, or what is held.
    fn row_at(&self, t: u64) -> &[f64] {
        if !self.rows.is_empty() && t >= self.start {
            let i = ((t - self.start) as usize).min(self.rows.len() - 1);
            return &self.rows[i];
        }
        &self.hold
    }

    fn plan_done(&self, t: u64) -> bool {
        self.rows.is_empty() || t >= self.start + self.rows.len() as u64
    }

    /// A prompt for the object with instance id `target` (the instance under the click in the
    /// ground-truth id buffer) at policy tick `t`, the arms measured at `measured`.
    pub fn on_prompt(
        &mut self,
        scene: &Scene,
        target: u16,
        t: u64,
        measured: &[f64],
    ) -> Result<(), ExpertError> {
        let i = scene
            .object_index(target)
            .ok_or(ExpertError::NotAnObject(target))?;
        if (0..scene.objects.len()).any(|j| scene.holder(j).is_some()) {
            tracing::info!(target, "scripted expert: an object is held; prompt queued");
            self.queued = Some(target);
            return Ok(());
        }
        Self::check_target(scene, target)?;
        let from = if self.plan_done(t) {
            measured.to_vec()
        } else {
            self.row_at(t).to_vec()
        };
        let (rows, handover) = self.plan_task(scene, i, from)?;
        tracing::info!(
            target,
            rows = rows.len(),
            handover = handover.is_some(),
            "scripted expert: planned pick and place"
        );
        self.rows = rows;
        self.handover_rows = handover;
        self.start = t;
        self.mode = Mode::Task(target);
        Ok(())
    }

    /// Whether instance `target` can be picked now: a graspable object lying on the table (or
    /// on its rod).
    pub fn check_target(scene: &Scene, target: u16) -> Result<(), ExpertError> {
        let i = scene
            .object_index(target)
            .ok_or(ExpertError::NotAnObject(target))?;
        if scene.objects[i].place != Place::Table && scene.objects[i].place != Place::OnRod {
            return Err(ExpertError::NotOnTable(target));
        }
        Ok(())
    }

    /// A reset at policy tick `t`: back home from where the arms are.
    pub fn on_reset(&mut self, scene: &Scene, t: u64, measured: &[f64]) {
        let from = if self.plan_done(t) {
            measured.to_vec()
        } else {
            self.row_at(t).to_vec()
        };
        self.queued = None;
        self.replan_from = None;
        self.handover_rows = None;
        let mut b = Builder {
            scene,
            config: &self.config,
            ik: &self.ik,
            rows: vec![from],
            handover: None,
        };
        // Lift any tool that is low (near objects) before swinging home.
        let mut lifts = Vec::new();
        for a in 0..scene.arms.len() {
            let tcp = b.tcp(a);
            if tcp.translation.z < 0.15 {
                let mut up = tcp;
                up.translation.z += 0.08;
                lifts.push((a, up));
            }
        }
        if !lifts.is_empty() && b.line(&lifts, "lift").is_err() {
            tracing::warn!("scripted expert: cannot lift before homing; going home directly");
        }
        Self::home_all(&mut b);
        self.rows = b.rows;
        self.start = t;
        self.mode = Mode::Homing;
        tracing::info!("scripted expert: reset, returning home");
    }

    fn home_all(b: &mut Builder<'_>) {
        let goals: Vec<(usize, Vec<f64>, Option<f64>)> = (0..b.scene.arms.len())
            .map(|a| {
                let h = &b.scene.arms[a].home;
                let n = b.scene.arms[a].joints();
                (a, h[..n].to_vec(), None)
            })
            .collect();
        b.joint_move(&goals);
        let grips: Vec<(usize, f64)> = (0..b.scene.arms.len())
            .map(|a| (a, b.scene.arms[a].home.last().copied().unwrap_or(1.0)))
            .collect();
        b.grip(&grips);
    }

    /// Seed joints for a top-down pose of arm `a`: the home pose (which looks down).
    fn plan_task(
        &mut self,
        scene: &Scene,
        i: usize,
        from: Vec<f64>,
    ) -> Result<(Vec<Vec<f64>>, Option<Span>), ExpertError> {
        let o = &scene.objects[i];
        let c = o.center();
        let (goal_xy, goal_z, placer) = self.goal(scene, i)?;
        let picker = match self.kind {
            TaskKind::BlockSorting => arm_on_side(scene, c.y),
            TaskKind::RingPlacement => placer,
        };
        self.arms_used = (picker, placer);
        let mut b = Builder {
            scene,
            config: &self.config,
            ik: &self.ik,
            rows: vec![from],
            handover: None,
        };
        // Fingers across the block's faces (its yaw modulo 90 deg, nearest to across the arm's
        // reach), or any direction for a ring.
        let base_dir = c.coords
            - scene.arms[picker].frames(&vec![0.0; scene.arms[picker].joints()])[1]
                .translation
                .vector;
        let reach_yaw = base_dir.y.atan2(base_dir.x) + std::f64::consts::FRAC_PI_2;
        let quarter = std::f64::consts::FRAC_PI_2;
        let phi0 = match o.shape {
            crate::scene::Shape::Ring { .. } => reach_yaw,
            _ => o.yaw() + ((reach_yaw - o.yaw()) / quarter).round() * quarter,
        };
        // The same finger axis flipped first (the gripper is symmetric), then the other axis
        // of a block (any axis grips a ring or a square ring across its outside).
        let candidates: Vec<Isometry3<f64>> = [0.0, 2.0, 1.0, -1.0]
            .iter()
            .map(|k| {
                tcp_pose(
                    c + Vector3::z() * self.config.approach,
                    top_down(phi0 + k * quarter),
                )
            })
            .collect();
        let seed = b.joints(picker);
        let (above, q_above) = b.solve_nearest(picker, &candidates, &seed, "above the object")?;
        let grasp = tcp_pose(c, above.rotation);
        b.joint_move(&[(picker, q_above, Some(1.0))]);
        b.line(&[(picker, grasp)], "grasp")?;
        b.grip(&[(picker, 0.0)]);
        self.replan_from = Some(b.rows.len());
        self.place_rest(&mut b, scene, i, picker, placer, goal_xy, goal_z, None)?;
        Ok((b.rows, b.handover))
    }

    /// Goal of object `i`: (x, y), height of the object's centre when let go, and the arm that
    /// places it.
    fn goal(&self, scene: &Scene, i: usize) -> Result<([f64; 2], f64, usize), ExpertError> {
        let o = &scene.objects[i];
        let h = o.shape.height();
        match self.kind {
            TaskKind::BlockSorting => {
                let bin = scene
                    .bins
                    .iter()
                    .find(|b| b.color == o.color.bin_class())
                    .ok_or(ExpertError::NoGoal(o.id))?;
                Ok((
                    bin.center,
                    bin.top() + 0.05 + h / 2.0,
                    arm_on_side(scene, bin.center[1]),
                ))
            }
            TaskKind::RingPlacement => {
                let rod = scene.rod.as_ref().ok_or(ExpertError::NoGoal(o.id))?;
                Ok((
                    rod.center,
                    rod.height + 0.03 + h / 2.0,
                    arm_on_side(scene, rod.center[1]),
                ))
            }
        }
    }

    /// The plan after the grasp: lift, (hand over,) place, home. `held` is the object's pose in
    /// the picker's TCP frame when known (after the grasp), else assumed centred.
    #[allow(clippy::too_many_arguments)]
    fn place_rest(
        &self,
        b: &mut Builder<'_>,
        scene: &Scene,
        i: usize,
        picker: usize,
        placer: usize,
        goal_xy: [f64; 2],
        goal_z: f64,
        held: Option<Isometry3<f64>>,
    ) -> Result<(), ExpertError> {
        let rel = held.unwrap_or_else(Isometry3::identity);
        let grasp_tcp = b.tcp(picker);
        let mut up = grasp_tcp;
        up.translation.z = up.translation.z.max(0.22);
        b.line(&[(picker, up)], "lift")?;
        let r = up.rotation;
        let mut placing_rel = rel;
        let mut placing_rot = r;
        if placer != picker {
            let h = Point3::from(self.config.handover_point);
            // Giver: fingers along world x at the handover point, the object's centre on it.
            let give_at = |rot: UnitQuaternion<f64>| {
                Isometry3::from_parts(
                    Translation3::from(h.coords - rot * rel.translation.vector),
                    rot,
                )
            };
            let seed = b.joints(picker);
            let (give_tcp, q_give) = b.solve_nearest(
                picker,
                &[
                    give_at(top_down(0.0)),
                    give_at(top_down(std::f64::consts::PI)),
                ],
                &seed,
                "handover (giver)",
            )?;
            // Taker: from its side, fingers vertical.
            let taker_base = scene.arms[placer].frames(&vec![0.0; scene.arms[placer].joints()])[1]
                .translation
                .vector;
            let s = (h.y - taker_base.y).signum();
            let obj_at = Point3::from((give_tcp * rel).translation.vector);
            let flip = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
            let pre_at = |rot: UnitQuaternion<f64>| {
                tcp_pose(obj_at, rot) * Isometry3::translation(0.0, 0.0, -0.12)
            };
            let seed = b.joints(placer);
            let (pre, q_pre) = b.solve_nearest(
                placer,
                &[pre_at(side_on(s)), pre_at(side_on(s) * flip)],
                &seed,
                "before the handover (taker)",
            )?;
            let take_rot = pre.rotation;
            let take = tcp_pose(obj_at, take_rot);
            // The handover phase: both arms to the handover point, the take, the giver away.
            let begin = b.rows.len();
            b.joint_move(&[(picker, q_give, None), (placer, q_pre, Some(1.0))]);
            b.line(&[(placer, take)], "handover (taker)")?;
            b.grip(&[(placer, 0.0)]);
            b.grip(&[(picker, 1.0)]);
            let mut away = b.tcp(picker);
            away.translation.z += 0.10;
            b.line(&[(picker, away)], "after the handover (giver)")?;
            b.handover = Some((begin, b.rows.len()));
            let home = scene.arms[picker].home[..scene.arms[picker].joints()].to_vec();
            b.joint_move(&[(picker, home, None)]);
            // In the taker's hand the object sits at its TCP (it closed on the object's centre).
            placing_rel = Isometry3::identity();
            placing_rot = take_rot;
        }
        // Over the goal: the object's centre above it.
        let obj_rot = placing_rot * placing_rel.rotation;
        let obj_goal =
            Isometry3::from_parts(Translation3::new(goal_xy[0], goal_xy[1], goal_z), obj_rot);
        let place_tcp = obj_goal * placing_rel.inverse();
        let over = {
            let mut p = place_tcp;
            p.translation.z += 0.06;
            p
        };
        // The object may be let go at any yaw (a block in a bin, a ring onto the rod): the
        // placing pose turned about the vertical through the object's centre, in eighths of a
        // turn, whichever the arm reaches with the least joint motion (the one the hand-over
        // left it in needs a wrist turn of up to 5 rad past a joint limit otherwise).
        let centre = Point3::new(goal_xy[0], goal_xy[1], goal_z);
        let candidates: Vec<Isometry3<f64>> = (0..8)
            .map(|k| {
                let turn = Isometry3::rotation_wrt_point(
                    UnitQuaternion::from_axis_angle(
                        &Vector3::z_axis(),
                        f64::from(k) * std::f64::consts::FRAC_PI_4,
                    ),
                    centre,
                );
                turn * over
            })
            .collect();
        let seed = b.joints(placer);
        let (over, q_over) = b.solve_nearest(placer, &candidates, &seed, "over the goal")?;
        let place_tcp = {
            let mut p = over;
            p.translation.z -= 0.06;
            p
        };
        b.joint_move(&[(placer, q_over, None)]);
        b.line(&[(placer, place_tcp)], "over the goal")?;
        b.wait(0.2);
        b.grip(&[(placer, 1.0)]);
        let mut away = b.tcp(placer);
        away.translation.z += 0.06;
        b.line(&[(placer, away)], "after placing")?;
        Self::home_all(b);
        let _ = i;
        Ok(())
    }

    /// Advances the expert to policy tick `t` with the scene's current state: recomputes the
    /// plan after the grasp once the picker holds the object, ends finished plans, starts a
    /// queued prompt. Call before [`Expert::chunk`].
    pub fn update(&mut self, scene: &Scene, t: u64, measured: &[f64]) {
        if let (Mode::Task(target), Some(from)) = (self.mode, self.replan_from) {
            let (picker, placer) = self.arms_used;
            if let Some(i) = scene.object_index(target) {
                if scene.holder(i) == Some(picker) {
                    let now = (t.saturating_sub(self.start)) as usize;
                    let cut = from.max(now + 1).min(self.rows.len() - 1);
                    let tcp = scene.arms[picker].tcp(
                        &scene.arm_slice(&self.rows[cut], picker)[..scene.arms[picker].joints()],
                    );
                    let rel = tcp.inverse() * scene.objects[i].pose;
                    let mut b = Builder {
                        scene,
                        config: &self.config,
                        ik: &self.ik,
                        rows: vec![self.rows[cut].clone()],
                        handover: None,
                    };
                    // Hold the gripper closed until the planned close has finished.
                    let remaining_close = from.saturating_sub(cut);
                    for _ in 0..remaining_close {
                        let mut r = b.last().clone();
                        let gi = b.offset(picker) + scene.arms[picker].joints();
                        r[gi] = 0.0;
                        b.rows.push(r);
                    }
                    if let Ok((goal_xy, goal_z, _)) = self.goal(scene, i) {
                        match self.place_rest(
                            &mut b,
                            scene,
                            i,
                            picker,
                            placer,
                            goal_xy,
                            goal_z,
                            Some(rel),
                        ) {
                            Ok(()) => {
                                // Row k of the builder is row cut + k of the plan.
                                self.handover_rows =
                                    b.handover.map(|(h0, h1)| (cut + h0, cut + h1));
                                self.rows.truncate(cut);
                                self.rows.extend(b.rows);
                            }
                            Err(e) => {
                                tracing::warn!(%e, "scripted expert: replanning after the grasp failed; keeping the plan")
                            }
                        }
                    }
                    self.replan_from = None;
                } else if t >= self.start + from as u64 + 5 {
                    // The gripper has closed without taking the object: keep going (the
                    // trial will be judged a bad grasp).
                    self.replan_from = None;
                }
            }
        }
        if self.plan_done(t) && self.mode != Mode::Idle {
            self.hold = self
                .rows
                .last()
                .cloned()
                .unwrap_or_else(|| measured.to_vec());
            self.rows.clear();
            self.handover_rows = None;
            self.mode = Mode::Idle;
            if let Some(next) = self.queued.take()
                && let Err(e) = self.on_prompt(scene, next, t, measured)
            {
                tracing::warn!(%e, "scripted expert: queued prompt not planned");
            }
        }
    }

    /// The actions of a chunk for policy tick `t_obs`: `chunk_len` rows of the plan (scene
    /// layout), flattened, as `f32`.
    pub fn chunk(&self, t_obs: u64) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.config.chunk_len * self.hold.len());
        for k in 0..self.config.chunk_len as u64 {
            out.extend(self.row_at(t_obs + k).iter().map(|&v| v as f32));
        }
        out
    }

    /// Whether the chunk for policy tick `t_obs` is flagged as a handover
    /// (`ActionChunk::handover`): the plan's handover phase overlaps ticks
    /// `t_obs ..= t_obs + HANDOVER_LEAD_TICKS` (see [`HANDOVER_LEAD_TICKS`]). False for plans
    /// without a handover, after a reset and while idle.
    pub fn handover(&self, t_obs: u64) -> bool {
        let Some((h0, h1)) = self.handover_rows else {
            return false;
        };
        if self.rows.is_empty() {
            return false;
        }
        let (begin, end) = (self.start + h0 as u64, self.start + h1 as u64);
        t_obs < end && t_obs + HANDOVER_LEAD_TICKS >= begin
    }

    /// Whether the expert is idle (no plan running).
    pub fn is_idle(&self) -> bool {
        self.mode == Mode::Idle
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use vca_robot::config::RobotConfig;

    use super::*;
    use crate::lockstep::LockstepSim;
    use crate::scene::SceneEvent;
    use crate::task::{TaskSpec, Variant};

    fn needs_handover(scene: &Scene, id: u16) -> bool {
        let o = &scene.objects[scene.object_index(id).unwrap()];
        let bin = scene
            .bins
            .iter()
            .find(|b| b.color == o.color.bin_class())
            .unwrap();
        arm_on_side(scene, o.center().y) != arm_on_side(scene, bin.center[1])
    }

    /// Picks a block of seed 1 (one that needs a handover, or not) on the lock-step simulation
    /// until the expert is idle; returns the handover flag of each policy tick's chunk and the
    /// tick index of the handover event.
    fn flags(handover: bool) -> (Vec<bool>, Option<usize>) {
        let cfg =
            RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"))
                .unwrap();
        let spec = TaskSpec {
            kind: TaskKind::BlockSorting,
            variant: Variant::Basic,
            seed: 1,
        };
        let mut sim = LockstepSim::new(&cfg, &spec).unwrap();
        let target = sim
            .scene
            .objects
            .iter()
            .map(|o| o.id)
            .find(|&id| needs_handover(&sim.scene, id) == handover)
            .unwrap();
        sim.prompt_instance(target).unwrap();
        let (mut out, mut handed) = (Vec::new(), None);
        while out.len() < 50 * 90 {
            let p = sim.policy_tick();
            while sim.policy_tick() == p {
                sim.servo_tick();
            }
            out.push(sim.expert.handover(sim.policy_tick()));
            for e in sim.take_events() {
                if matches!(e, SceneEvent::HandedOver { .. }) {
                    handed.get_or_insert(out.len() - 1);
                }
            }
            if sim.expert.is_idle() {
                break;
            }
        }
        assert!(sim.expert.is_idle(), "the pick did not finish");
        (out, handed)
    }

    #[test]
    fn chunks_are_flagged_during_the_handover_phase_only() {
        let (f, handed) = flags(true);
        let handed = handed.expect("the block was handed over");
        assert!(f[handed], "flagged when the object passes between the arms");
        let first = f.iter().position(|&x| x).unwrap();
        let last = f.iter().rposition(|&x| x).unwrap();
        assert!(f[first..=last].iter().all(|&x| x), "one phase, no gaps");
        assert!(
            first > 50,
            "not from the start: the pick comes first ({first})"
        );
        assert!(
            last + 50 < f.len(),
            "not to the end: the placing arm goes on alone ({last} of {})",
            f.len()
        );
        // A pick without a handover is never flagged.
        let (f, handed) = flags(false);
        assert!(handed.is_none());
        assert!(f.iter().all(|&x| !x), "a one-arm pick flagged a handover");
    }
}
