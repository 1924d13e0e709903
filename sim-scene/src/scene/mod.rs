//! The tabletop scene: a table, the two arms posed from joint positions, the task's objects,
//! bins and rod, cameras; [`Scene::set_positions`] advances the grasp rules ([`grasp`]),
//! [`Scene::render`] draws a camera's view with its instance ids.
//!
//! Instance ids: task objects `1..=64` (what masks are made of), bins [`BIN_ID_BASE`]`+i`, the
//! rod [`ROD_ID`], the table [`TABLE_ID`], arm `i` [`ARM_ID_BASE`]`+i`; 0 is the background.

pub mod grasp;
pub mod objects;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use vca_robot::config::RobotConfig;

use crate::arm::{ArmError, ArmModel, MAX_GAP};
use crate::render::{DrawList, Frame, Paint, PinholeCamera, TableTexture, render};
use grasp::GraspTolerance;
pub use objects::{Bin, ColorClass, Object, Place, Rod, Shape};

/// Id of bin 0; bin `i` is `BIN_ID_BASE + i`.
pub const BIN_ID_BASE: u16 = 100;
/// Id of the rod.
pub const ROD_ID: u16 = 120;
/// Id of the table.
pub const TABLE_ID: u16 = 200;
/// Id of arm 0; arm `i` is `ARM_ID_BASE + i`.
pub const ARM_ID_BASE: u16 = 210;
/// Background colour (the room), rgb8.
pub const BACKGROUND: [u8; 3] = [92, 98, 108];

/// The table top: its surface is the plane z = 0 (the arms' bases stand on it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table {
    /// x range, m.
    pub x: [f64; 2],
    /// y range, m.
    pub y: [f64; 2],
    /// Cloth on it.
    pub texture: TableTexture,
}

impl Default for Table {
    fn default() -> Self {
        Table {
            x: [-0.25, 1.05],
            y: [-0.85, 0.85],
            texture: TableTexture::Plain,
        }
    }
}

/// Why a scene cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// An arm's chain.
    #[error(transparent)]
    Arm(#[from] ArmError),
    /// A camera's parent link is neither the world nor an arm's tip link.
    #[error("camera {camera:?}: parent link {link:?} is neither the root nor an arm's tip link")]
    CameraParent {
        /// Camera name.
        camera: String,
        /// Its parent link.
        link: String,
    },
    /// A joint-position vector of the wrong length.
    #[error("{got} positions given; the scene's arms take {want} (joints and gripper per arm)")]
    Dimension {
        /// Length given.
        got: usize,
        /// Length expected.
        want: usize,
    },
}

/// Where a camera is mounted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mount {
    /// Fixed in the world.
    World,
    /// On arm `0`'s tool frame.
    Tool(usize),
}

/// A named camera and its mount; `camera.pose` is relative to the mount.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneCamera {
    /// Name (`head`, `wrist_left`, ...): the topic's last segment and the image's frame_id.
    pub name: String,
    /// Mount.
    pub mount: Mount,
    /// Intrinsics, size and pose relative to the mount.
    pub camera: PinholeCamera,
}

/// What happened in the scene (for task evaluation and logs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneEvent {
    /// Arm `arm` took object `object` from the table, a bin or the rod.
    Grasped {
        /// Arm index.
        arm: usize,
        /// Object id.
        object: u16,
    },
    /// Arm `to` took object `object` from arm `from`.
    HandedOver {
        /// Arm that held it.
        from: usize,
        /// Arm that took it.
        to: usize,
        /// Object id.
        object: u16,
    },
    /// Arm `arm` let go of `object`, which landed at `place`.
    Released {
        /// Arm index.
        arm: usize,
        /// Object id.
        object: u16,
        /// Where it came to rest.
        place: Place,
    },
}

impl SceneEvent {
    /// The object of the first grasp among `events`, if any.
    pub fn first_grasped(events: &[SceneEvent]) -> Option<u16> {
        events.iter().find_map(|e| match e {
            SceneEvent::Grasped { object, .. } => Some(*object),
            _ => None,
        })
    }

    /// How many handovers `events` hold.
    pub fn handovers(events: &[SceneEvent]) -> usize {
        events
            .iter()
            .filter(|e| matches!(e, SceneEvent::HandedOver { .. }))
            .count()
    }
}

/// The simulated tabletop.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The arms, in config order.
    pub arms: Vec<ArmModel>,
    /// Cameras, in config order.
    pub cameras: Vec<SceneCamera>,
    /// The table.
    pub table: Table,
    /// Graspable objects.
    pub objects: Vec<Object>,
    /// Bins.
    pub bins: Vec<Bin>,
    /// The rod (ring placement).
    pub rod: Option<Rod>,
    /// Grasp tolerances.
    pub tolerance: GraspTolerance,
    /// Current positions: per arm its joints (rad) then gripper opening [0, 1].
    positions: Vec<f64>,
    /// Finger gap of each arm at the last step, m.
    gaps: Vec<f64>,
    /// Per arm: the held object's index and its pose in the tool-centre-point frame.
    held: Vec<Option<(usize, Isometry3<f64>)>>,
    events: Vec<SceneEvent>,
    list: DrawList,
}

/// The default cameras when the config names none: a head camera looking down at the table
/// from the front and a camera on each wrist looking along the fingers (640x480).
pub fn default_cameras(arms: usize) -> Vec<SceneCamera> {
    let head = PinholeCamera {
        width: 640,
        height: 480,
        fx: 500.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
        // In front of the table looking back at the arms, 54 deg down at (0.45, 0, 0).
        pose: Isometry3::from_parts(
            Translation3::new(1.1, 0.0, 0.9),
            UnitQuaternion::from_euler_angles(-2.517, 0.0, std::f64::consts::FRAC_PI_2),
        ),
    };
    let mut out = vec![SceneCamera {
        name: "head".into(),
        mount: Mount::World,
        camera: head,
    }];
    for a in 0..arms {
        out.push(SceneCamera {
            name: format!("wrist_{a}"),
            mount: Mount::Tool(a),
            camera: PinholeCamera {
                fx: 450.0,
                fy: 450.0,
                pose: Isometry3::translation(0.0, 0.06, 0.02),
                ..head
            },
        });
    }
    out
}

impl Scene {
    /// The config's arms (at their home poses) and cameras, with nothing on the table.
    pub fn from_config(config: &RobotConfig) -> Result<Self, SceneError> {
        let arms = (0..config.arms.len())
            .map(|i| ArmModel::from_config(config, i))
            .collect::<Result<Vec<_>, _>>()?;
        let root = config
            .urdf
            .joints
            .iter()
            .find(|j| {
                !config
                    .urdf
                    .joints
                    .iter()
                    .any(|k| k.child.link == j.parent.link)
            })
            .map(|j| j.parent.link.clone())
            .unwrap_or_else(|| "world".into());
        let mut cameras = Vec::new();
        for c in &config.cameras {
            let mount = if c.parent_link == root {
                Mount::World
            } else if let Some(i) = config.arms.iter().position(|a| a.tip_link == c.parent_link) {
                Mount::Tool(i)
            } else {
                return Err(SceneError::CameraParent {
                    camera: c.name.clone(),
                    link: c.parent_link.clone(),
                });
            };
            let [fx, fy, cx, cy] = c.intrinsics;
            let [x, y, z] = c.pose.xyz;
            let [r, p, yw] = c.pose.rpy;
            cameras.push(SceneCamera {
                name: c.name.clone(),
                mount,
                camera: PinholeCamera {
                    width: c.width,
                    height: c.height,
                    fx,
                    fy,
                    cx,
                    cy,
                    pose: Isometry3::from_parts(
                        Translation3::new(x, y, z),
                        UnitQuaternion::from_euler_angles(r, p, yw),
                    ),
                },
            });
        }
        if cameras.is_empty() {
            cameras = default_cameras(arms.len());
        }
        let positions: Vec<f64> = arms.iter().flat_map(|a| a.home.iter().copied()).collect();
        let gaps = arms
            .iter()
            .map(|a| a.home.last().copied().unwrap_or(1.0) * MAX_GAP)
            .collect();
        let n = arms.len();
        Ok(Scene {
            arms,
            cameras,
            table: Table::default(),
            objects: Vec::new(),
            bins: Vec::new(),
            rod: None,
            tolerance: GraspTolerance::default(),
            positions,
            gaps,
            held: vec![None; n],
            events: Vec::new(),
            list: DrawList::default(),
        })
    }

    /// Length of a position vector: per arm its joints and the gripper.
    pub fn dim(&self) -> usize {
        self.arms.iter().map(|a| a.joints() + 1).sum()
    }

    /// Current positions (per arm: joints in rad, then gripper opening in [0, 1]).
    pub fn positions(&self) -> &[f64] {
        &self.positions
    }

    /// Arm `a`'s slice of `positions` (joints then gripper).
    pub fn arm_slice<'p>(&self, positions: &'p [f64], a: usize) -> &'p [f64] {
        let start: usize = self.arms[..a].iter().map(|x| x.joints() + 1).sum();
        &positions[start..start + self.arms[a].joints() + 1]
    }

    /// The index of the object with instance id `id`.
    pub fn object_index(&self, id: u16) -> Option<usize> {
        self.objects.iter().position(|o| o.id == id)
    }

    /// The arm holding object index `i`, if any.
    pub fn holder(&self, i: usize) -> Option<usize> {
        self.held
            .iter()
            .position(|h| matches!(h, Some((j, _)) if *j == i))
    }

    /// Events since the last [`Scene::take_events`].
    pub fn take_events(&mut self) -> Vec<SceneEvent> {
        std::mem::take(&mut self.events)
    }

    /// Moves the arms to `positions` (per arm: joints in rad, then gripper opening [0, 1]) and
    /// applies the grasp rules to the motion since the last call.
    pub fn set_positions(&mut self, positions: &[f64]) -> Result<(), SceneError> {
        if positions.len() != self.dim() {
            return Err(SceneError::Dimension {
                got: positions.len(),
                want: self.dim(),
            });
        }
        self.positions.copy_from_slice(positions);
        let tol = self.tolerance;
        for a in 0..self.arms.len() {
            let p = self.arm_slice(positions, a);
            let n = self.arms[a].joints();
            let tcp = self.arms[a].tcp(&p[..n]);
            let gap = p[n].clamp(0.0, 1.0) * MAX_GAP;
            let prev_gap = self.gaps[a];
            self.gaps[a] = gap;
            if let Some((i, rel)) = self.held[a] {
                let w = grasp::width_across(&tcp, &self.objects[i]);
                if grasp::releases(gap, w, &tol) {
                    self.held[a] = None;
                    let (place, pose) =
                        grasp::landing(&self.objects[i], &self.bins, self.rod.as_ref());
                    let o = &mut self.objects[i];
                    o.place = place;
                    o.pose = pose;
                    self.events.push(SceneEvent::Released {
                        arm: a,
                        object: o.id,
                        place,
                    });
                } else {
                    self.objects[i].pose = tcp * rel;
                }
                continue;
            }
            // Of the objects the closing fingers surround (packed rings: a neighbour can fit
            // too), the one whose centre is nearest the tool centre point is taken.
            let at = nalgebra::Point3::from(tcp.translation.vector);
            let off_centre = |k: usize| nalgebra::distance(&self.objects[k].center(), &at);
            let taken = (0..self.objects.len())
                .filter(|&i| grasp::takes(&tcp, prev_gap, gap, &self.objects[i], &tol))
                .min_by(|&i, &j| off_centre(i).total_cmp(&off_centre(j)));
            if let Some(i) = taken {
                let rel = tcp.inverse() * self.objects[i].pose;
                let id = self.objects[i].id;
                if let Some(from) = self.holder(i) {
                    self.held[from] = None;
                    self.events.push(SceneEvent::HandedOver {
                        from,
                        to: a,
                        object: id,
                    });
                } else {
                    self.events.push(SceneEvent::Grasped { arm: a, object: id });
                }
                self.held[a] = Some((i, rel));
                self.objects[i].place = Place::Held(a);
            }
        }
        Ok(())
    }

    /// Finger gap of arm `a` as drawn, m: the drive's gap, or the held object's width.
    pub fn drawn_gap(&self, a: usize) -> f64 {
        let p = self.arm_slice(&self.positions, a);
        let n = self.arms[a].joints();
        match self.held[a] {
            Some((i, _)) => {
                let tcp = self.arms[a].tcp(&p[..n]);
                self.gaps[a].max(grasp::width_across(&tcp, &self.objects[i]))
            }
            None => self.gaps[a],
        }
    }

    /// Camera `c` with its pose in the world frame at the current positions.
    pub fn world_camera(&self, c: usize) -> PinholeCamera {
        let sc = &self.cameras[c];
        let mut cam = sc.camera;
        if let Mount::Tool(a) = sc.mount {
            let p = self.arm_slice(&self.positions, a);
            cam.pose = self.arms[a].tool(&p[..self.arms[a].joints()]) * cam.pose;
        }
        cam
    }

    /// Index of the camera named `name`.
    pub fn camera_index(&self, name: &str) -> Option<usize> {
        self.cameras.iter().position(|c| c.name == name)
    }

    fn build_list(&mut self) {
        let mut list = std::mem::take(&mut self.list);
        list.clear();
        let t = self.table;
        let top = Isometry3::translation((t.x[0] + t.x[1]) / 2.0, (t.y[0] + t.y[1]) / 2.0, -0.025);
        list.cuboid(
            &top,
            Vector3::new((t.x[1] - t.x[0]) / 2.0, (t.y[1] - t.y[0]) / 2.0, 0.025),
            Paint::Texture(t.texture),
            TABLE_ID,
        );
        for (a, arm) in self.arms.iter().enumerate() {
            let p = self.arm_slice(&self.positions, a);
            arm.draw(
                &p[..arm.joints()],
                self.drawn_gap(a),
                &mut list,
                ARM_ID_BASE + a as u16,
            );
        }
        for b in &self.bins {
            b.draw(&mut list);
        }
        if let Some(r) = &self.rod {
            r.draw(&mut list);
        }
        for o in &self.objects {
            o.draw(&mut list);
        }
        self.list = list;
    }

    /// Renders camera `c` at its configured size into `frame` (resized if needed).
    pub fn render(&mut self, c: usize, frame: &mut Frame) {
        let cam = self.world_camera(c);
        self.render_with(&cam, frame);
    }

    /// Renders the scene as seen by `camera` (any size) into `frame` (resized if needed).
    pub fn render_with(&mut self, camera: &PinholeCamera, frame: &mut Frame) {
        if (frame.width, frame.height) != (camera.width, camera.height) {
            *frame = Frame::new(camera.width, camera.height);
        }
        self.build_list();
        render(camera, &self.list, BACKGROUND, frame);
    }

    /// Triangles drawn per frame at the current state.
    pub fn triangles(&mut self) -> usize {
        self.build_list();
        self.list.tris.len()
    }
}
