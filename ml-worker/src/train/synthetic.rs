//! A synthetic mask-ambiguity task (the paper's ambiguity, at toy scale): several identical
//! white squares on a background whose colour encodes the position (red grows with x, green
//! with y, blue constant), and the correct action is the centre of the one square the mask
//! marks. Without the mask the marked square cannot be told from the others, so a policy
//! without mask input can do no better than chance (1 / `n_objects`).
//!
//! Squares sit at the centres of a `grid` x `grid` lattice of cells (distinct cells), so every
//! position is seen in training while scenes (which cells, which one is marked) are mostly new
//! at evaluation. Each episode is one scene: `idle_steps` idle ticks first (empty mask, the
//! action holds the home position (0, 0)), then `active_steps` ticks with the mask on the
//! marked square and the actions its centre; actions past the episode's end are padding.
//! Proprio is the home position plus small noise (it carries no information about the
//! target). Positions and actions are in [-1, 1] (image coordinates scaled), x then y.

use rand::rngs::StdRng;
use rand::seq::index::sample;
use rand::{Rng, SeedableRng};

use super::dataset::{Sample, VecDataset};
use crate::policy::vca::VcaConfig;
use crate::policy::vca::VcaPolicy;
use crate::policy::vca::observation::{Image, Mask, Observation, PredictError};

/// The generator's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct MaskTask {
    /// Image side, pixels (square images).
    pub size: usize,
    /// Lattice cells per side.
    pub grid: usize,
    /// Square side, pixels.
    pub object_size: usize,
    /// Identical squares per scene.
    pub n_objects: usize,
    /// Idle ticks at the start of each episode.
    pub idle_steps: usize,
    /// Ticks with the mask set.
    pub active_steps: usize,
    /// Actions per chunk.
    pub chunk_size: usize,
}

/// One scene: the squares' centres ([-1, 1]) and which one is marked.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Centres, (x, y) in [-1, 1].
    pub centres: Vec<[f32; 2]>,
    /// The marked square.
    pub marked: usize,
    cells: Vec<(usize, usize)>,
}

impl MaskTask {
    /// The task for a `vca-small`-like config (square images of its first camera, its chunk
    /// size): 3 squares of 4 px on a 4x4 lattice, 1 idle and 2 active ticks per episode.
    pub fn for_config(config: &VcaConfig) -> Self {
        MaskTask {
            size: config.cameras[0].height as usize,
            grid: 4,
            object_size: 4,
            n_objects: 3,
            idle_steps: 1,
            active_steps: 2,
            chunk_size: config.chunk_size as usize,
        }
    }

    /// A random scene.
    pub fn scene(&self, rng: &mut StdRng) -> Scene {
        let cells: Vec<(usize, usize)> = sample(rng, self.grid * self.grid, self.n_objects)
            .into_iter()
            .map(|c| (c % self.grid, c / self.grid))
            .collect();
        let cell = self.size as f32 / self.grid as f32;
        let centres = cells
            .iter()
            .map(|&(cx, cy)| {
                let px = |c: usize| (c as f32 + 0.5) * cell;
                [
                    px(cx) / self.size as f32 * 2.0 - 1.0,
                    px(cy) / self.size as f32 * 2.0 - 1.0,
                ]
            })
            .collect();
        Scene {
            centres,
            marked: rng.random_range(0..self.n_objects),
            cells,
        }
    }

    /// The pixel rectangle of square `i`: (x0, y0) inclusive, side `object_size`.
    fn rect(&self, scene: &Scene, i: usize) -> (usize, usize) {
        let cell = self.size / self.grid;
        let (cx, cy) = scene.cells[i];
        let off = (cell - self.object_size.min(cell)) / 2;
        (cx * cell + off, cy * cell + off)
    }

    /// The RGB image of `scene`.
    pub fn image(&self, scene: &Scene) -> Image {
        let n = self.size;
        let mut data = vec![0u8; n * n * 3];
        for y in 0..n {
            for x in 0..n {
                let p = (y * n + x) * 3;
                data[p] = (x * 200 / n) as u8;
                data[p + 1] = (y * 200 / n) as u8;
                data[p + 2] = 60;
            }
        }
        for i in 0..scene.centres.len() {
            let (x0, y0) = self.rect(scene, i);
            for y in y0..y0 + self.object_size {
                for x in x0..x0 + self.object_size {
                    data[(y * n + x) * 3..(y * n + x) * 3 + 3].fill(255);
                }
            }
        }
        Image {
            height: n,
            width: n,
            data,
        }
    }

    /// The mask of the marked square (or an empty one).
    pub fn mask(&self, scene: &Scene, set: bool) -> Mask {
        let n = self.size;
        let mut m = Mask::empty(n, n);
        if set {
            let (x0, y0) = self.rect(scene, scene.marked);
            for y in y0..y0 + self.object_size {
                m.data[y * n + x0..y * n + x0 + self.object_size].fill(1);
            }
        }
        m
    }

    /// `episodes` episodes for `config` (masks only when it has masked views), seeded.
    pub fn dataset(&self, config: &VcaConfig, episodes: usize, seed: u64) -> VecDataset {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut out = Vec::new();
        let total = self.idle_steps + self.active_steps;
        for episode in 0..episodes {
            let scene = self.scene(&mut rng);
            let image = self.image(&scene);
            for t in 0..total {
                let idle = t < self.idle_steps;
                let mut actions = Vec::with_capacity(self.chunk_size * 2);
                let mut action_is_pad = Vec::with_capacity(self.chunk_size);
                for k in 0..self.chunk_size {
                    let step = t + k;
                    let a = if step < self.idle_steps {
                        [0.0, 0.0]
                    } else {
                        scene.centres[scene.marked]
                    };
                    actions.extend_from_slice(&a);
                    action_is_pad.push(step >= total);
                }
                out.push(Sample {
                    images: vec![image.clone(); config.cameras.len()],
                    masks: (0..config.masked_cameras().count())
                        .map(|_| self.mask(&scene, !idle))
                        .collect(),
                    proprio: self.proprio(&mut rng, config.proprio_dim as usize),
                    actions,
                    action_handover: vec![false; action_is_pad.len()],
                    action_is_pad,
                    idle,
                    episode,
                });
            }
        }
        VecDataset(out)
    }

    /// Home position plus noise of 0.05.
    fn proprio(&self, rng: &mut StdRng, dim: usize) -> Vec<f32> {
        (0..dim).map(|_| rng.random_range(-0.05..0.05)).collect()
    }

    /// The observation of an active tick of `scene` for `config`, and the camera names.
    pub fn observation(&self, config: &VcaConfig, scene: &Scene, rng: &mut StdRng) -> Observation {
        let image = self.image(scene);
        Observation {
            images: config
                .cameras
                .iter()
                .map(|c| (c.name.clone(), image.clone()))
                .collect(),
            masks: config
                .masked_cameras()
                .map(|c| (c.name.clone(), self.mask(scene, true)))
                .collect(),
            proprio: self.proprio(rng, config.proprio_dim as usize),
        }
    }

    /// The fraction of `n_scenes` fresh scenes (seeded) where the policy's chunk, averaged
    /// over its actions, is nearest to the marked square: 1 / `n_objects` is chance.
    pub fn accuracy(
        &self,
        policy: &VcaPolicy,
        n_scenes: usize,
        seed: u64,
    ) -> Result<f64, PredictError> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut hits = 0usize;
        for _ in 0..n_scenes {
            let scene = self.scene(&mut rng);
            let obs = self.observation(policy.config(), &scene, &mut rng);
            let chunk = policy.predict_chunk(&obs)?;
            let mut mean = [0f32; 2];
            for k in 0..chunk.chunk_size {
                let a = chunk.action(k);
                mean[0] += a[0] / chunk.chunk_size as f32;
                mean[1] += a[1] / chunk.chunk_size as f32;
            }
            hits += usize::from(Self::nearest(&scene, mean) == scene.marked);
        }
        Ok(hits as f64 / n_scenes.max(1) as f64)
    }

    /// The square nearest to `point` ((x, y) in [-1, 1]).
    pub fn nearest(scene: &Scene, point: [f32; 2]) -> usize {
        let d = |c: &[f32; 2]| (c[0] - point[0]).powi(2) + (c[1] - point[1]).powi(2);
        (0..scene.centres.len())
            .min_by(|&a, &b| d(&scene.centres[a]).total_cmp(&d(&scene.centres[b])))
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::dataset::{Dataset, check_sample};

    #[test]
    fn scenes_have_identical_squares_and_one_marked() {
        let config = VcaConfig::named("vca-small").unwrap();
        let task = MaskTask::for_config(&config);
        let data = task.dataset(&config, 5, 7);
        assert_eq!(data.len(), 15);
        for i in 0..data.len() {
            check_sample(&config, i, &data.get(i).unwrap()).unwrap();
        }
        let s = data.get(1).unwrap();
        assert!(!s.idle && data.get(0).unwrap().idle);
        assert_eq!(
            data.get(0).unwrap().masks[0]
                .data
                .iter()
                .filter(|&&b| b != 0)
                .count(),
            0
        );
        assert_eq!(s.masks[0].data.iter().filter(|&&b| b != 0).count(), 16);
        // Three white squares of 16 px.
        let white = s.images[0]
            .data
            .chunks(3)
            .filter(|p| p == &[255, 255, 255])
            .count();
        assert_eq!(white, 48);
        // The last tick's chunk is padded after its first action.
        assert_eq!(
            data.get(2).unwrap().action_is_pad,
            [false, true, true, true]
        );
        // The marked square's centre is under the mask.
        let mut rng = StdRng::seed_from_u64(1);
        let scene = task.scene(&mut rng);
        let m = task.mask(&scene, true);
        let [x, y] = scene.centres[scene.marked];
        let px = |v: f32| ((v + 1.0) / 2.0 * 32.0) as usize;
        assert_eq!(m.data[px(y) * 32 + px(x)], 1);
        assert_eq!(MaskTask::nearest(&scene, [x + 0.01, y]), scene.marked);
    }
}
