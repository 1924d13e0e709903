//! Simulation step + render time per frame (`cargo bench -p vca-sim-scene --bench render`):
//! the head camera at 640x480 on the block-sorting scene, with the scene step (grasp rules,
//! arm poses) before each frame; and one frame of each wrist camera. Prints `name value unit`.

use std::path::Path;

use vca_robot::config::RobotConfig;
use vca_sim_scene::render::Frame;
use vca_sim_scene::scene::Scene;
use vca_sim_scene::task::{self, TaskKind, TaskSpec, Variant};
use vca_test_support::median_time_per_call;

fn main() {
    let root = vca_test_support::workspace_root();
    let config =
        RobotConfig::load(&root.join(Path::new("config/sim.toml"))).expect("config/sim.toml");
    for (name, variant) in [("plain", Variant::Basic), ("plaid", Variant::DarkPlaid)] {
        let mut scene = Scene::from_config(&config).expect("scene");
        task::populate(
            &mut scene,
            &TaskSpec {
                kind: TaskKind::BlockSorting,
                variant,
                seed: 1,
            },
        );
        let mut frame = Frame::new(640, 480);
        let head = scene.camera_index("head").unwrap_or(0);
        let cam = scene.world_camera(head).resized(640, 480);
        let mut q = scene.positions().to_vec();
        let mut k = 0u64;
        let t = median_time_per_call(|| {
            k += 1;
            q[0] = 0.001 * (k % 100) as f64;
            scene.set_positions(&q).expect("dimension");
            scene.render_with(&cam, &mut frame);
        });
        println!("sim_step_render_head_640x480_{name} {:.0} us", t * 1e6);
        println!("sim_triangles_{name} {} count", scene.triangles());
        for c in 0..scene.cameras.len() {
            if scene.cameras[c].name == "head" {
                continue;
            }
            let cam = scene.world_camera(c).resized(640, 480);
            let t = median_time_per_call(|| scene.render_with(&cam, &mut frame));
            println!(
                "sim_render_{}_640x480_{name} {:.0} us",
                scene.cameras[c].name,
                t * 1e6
            );
        }
    }
}
