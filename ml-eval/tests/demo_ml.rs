//! `vca demo --policy ml` end to end: the launcher starts the simulated drives, `vca-rt`, the
//! tabletop's cameras (`vca-sim-scene --scene-only`) and the ml-worker `vca-ml` with a policy
//! checkpoint of the simulation's small VCA configuration and a random-weight tracker (no
//! tracker weights exist here), all separate processes over zenoh. A click goes to the tracker,
//! whose masks and the policy's chunks come from `vca-ml`: rt-core accepts the worker's chunks,
//! the demo says plainly which models run (and that the tracker's weights are random), and it
//! shuts down cleanly. The policy's output is pinned to the home pose by its normalisation
//! statistics (what a random network does is not what this tests: the path is). And the
//! committed trained checkpoint, on the simulator's masks, sorts the block it learned.

use std::path::{Path, PathBuf};
use std::process::Command;

use vca_ml_eval::PolicySource;
use vca_ml_eval::configs::SimModel;
use vca_ml_worker::policy::vca::{NormStats, VcaPolicy};
use vca_robot::action_bounds::ActionBounds;
use vca_robot::config::RobotConfig;
use vca_sim_scene::lockstep::LockstepSim;
use vca_sim_scene::task::{TaskKind, TaskSpec, Variant};
use vca_test_support::{assert_no_chunk_refused_for_its_contents, figure};

/// `target/<profile>/` of this test binary (where `vca` and its siblings are built).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_owned()
}

/// The launcher and the processes it starts, built first when missing (a package's tests only
/// get their own package's binaries; the workspace's test run builds them all).
fn demo_binaries() -> PathBuf {
    let dir = target_dir();
    let names = ["vca", "vca-rt", "vca-sim-drives", "vca-sim-scene", "vca-ml"];
    if names.iter().any(|n| !dir.join(n).exists()) {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "-p", "vca-launcher", "-p", "vca-rt-core"])
            .args(["-p", "vca-sim-mock", "-p", "vca-sim-scene", "--bins"])
            .args(["-p", "vca-ml-worker", "--bin", "vca-ml"])
            .status()
            .unwrap();
        assert!(status.success(), "building the demo's binaries");
    }
    dir.join("vca")
}

/// A checkpoint of the simulation's small VCA whose actions are the robot's home pose (to
/// within 1e-4 rad: the action statistics' mean is home, their spread tiny), except the
/// grippers, predicted at `gripper` (outside [0, 1] makes the worker clamp them, as an
/// undertrained policy's grippers at 1.008-1.05 once needed).
fn home_checkpoint(dir: &Path, config: &Path, gripper: f32) {
    tch::manual_seed(5);
    let model = SimModel::default();
    let mut c = model.config(true).unwrap();
    c.device = "cpu".into();
    let mut stats = NormStats::identity(
        model.cameras.len(),
        model.proprio_dim as usize,
        model.action_dim as usize,
    );
    let robot = RobotConfig::load(config).unwrap();
    let mut home: Vec<f32> = robot
        .arms
        .iter()
        .flat_map(|a| a.home.iter().map(|&q| q as f32))
        .collect();
    assert_eq!(home.len(), model.action_dim as usize);
    let mut g = 0;
    for arm in &robot.arms {
        g += arm.joint.len();
        home[g] = gripper;
        g += 1;
    }
    stats.action.mean = home;
    stats.action.std = vec![1e-5; model.action_dim as usize];
    VcaPolicy::new(c, stats).unwrap().save(dir).unwrap();
}

#[test]
fn the_demo_runs_the_ml_worker_with_a_trained_policy_checkpoint() {
    let vca = demo_binaries();
    let dir = tempfile::tempdir().unwrap();
    let config = vca_test_support::sim_config::sim_config(dir.path());
    let ckpt = dir.path().join("vca");
    // The grippers predicted past their open limit (1.0): rt-core would reject every chunk as
    // out of range; the worker clamps them into the robot's ranges.
    home_checkpoint(&ckpt, &config, 1.02);
    let out = Command::new(vca)
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args(["--policy", "ml", "--random-tracker", "tiny"])
        .arg("--policy-checkpoint")
        .arg(&ckpt)
        .args(["--seed", "1", "--fps", "5", "--no-console"])
        // Head-camera pixel of a block (any pixel: the random tracker's mask is meaningless).
        .args(["--click", "320,300", "--duration-s", "20"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "vca demo --policy ml failed:\n{stdout}\n{stderr}"
    );
    assert!(
        stdout.contains("running: drives x14 (vca-sim-drives), vca-rt, vca-sim-scene, vca-ml"),
        "{stdout}"
    );
    assert!(
        stdout.contains("masks: tracker tiny:random (RANDOM WEIGHTS: its masks are meaningless)"),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!(
            "policy: sim-vca-small:{} (vca-ml on cpu",
            ckpt.display()
        )),
        "the demo names the policy checkpoint:\n{stdout}"
    );
    assert!(
        !stdout.contains("scripted expert"),
        "the expert must not run beside the worker:\n{stdout}"
    );
    assert!(stdout.contains("clicked class 0 at 320,300"), "{stdout}");
    // The worker's chunks reached rt-core and were executed; none was refused for its
    // contents (range, shape, values). A chunk that arrives after its last action's tick is
    // refused as stale: that is the CPU worker's latency on a loaded 2-core host (seen: 3 of
    // 210), not the acceptance path this tests.
    assert!(figure(&stdout, "demo_chunks_accepted ") >= 10.0, "{stdout}");
    assert_no_chunk_refused_for_its_contents(&stdout);
}

/// The committed trained checkpoint (`ml-eval/checkpoints/sim-vca-small-scene0`: a VCA policy
/// that memorised block 4 of scene 0) across the real processes, on the simulator's
/// ground-truth masks (`--masks ground-truth`: vca-sim-scene publishes them, vca-ml runs the
/// policy alone), with frames rendered at the policy's 64x48 as in training: the click on block
/// 4 (`--click-target`: the one an eval trial of seed 0 targets) sorts it, and the demo and the
/// worker's health say where the masks came from.
#[test]
fn a_trained_policy_sorts_the_clicked_block_across_the_real_processes() {
    let vca = demo_binaries();
    let dir = tempfile::tempdir().unwrap();
    let config = vca_test_support::sim_config::sim_config(dir.path());
    let ckpt = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/sim-vca-small-scene0");
    let target = 4;
    let (x, y) = click_at_64x48(&config, 0, target);
    let out = Command::new(vca)
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args(["--policy", "ml", "--masks", "ground-truth"])
        .arg("--policy-checkpoint")
        .arg(&ckpt)
        .args([
            "--seed",
            "0",
            "--resolution",
            "64x48",
            "--fps",
            "25",
            "--no-console",
        ])
        // The scripted operator clicks what a `vca eval` trial of seed 0 targets: block 4.
        .arg("--click-target")
        .args(["--exit-after-place", "--duration-s", "120"])
        .output()
        .unwrap();
    // The demo's own report (what ran, events, figures) goes to the test log.
    let stdout = vca_test_support::succeeded(&out, "vca demo --policy ml --masks ground-truth");
    assert!(
        stdout.contains(&format!(
            "masks: simulator ground truth (vca-sim-scene); policy: sim-vca-small:{} (vca-ml on cpu",
            ckpt.display()
        )),
        "{stdout}"
    );
    assert!(!stdout.contains("scripted expert"), "{stdout}");
    assert!(
        stdout.contains(&format!(
            "clicked class 0 at {x},{y} (object {target}, the eval's target for seed 0)"
        )),
        "the click lands on block {target}'s pixel in the 64x48 head render:\n{stdout}"
    );
    assert!(
        stdout.contains(&format!("event prompt class=0 object={target}")),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("event grasped object={target}")),
        "the policy grasps the clicked block:\n{stdout}"
    );
    assert!(
        stdout.contains(&format!("released object={target}")) && stdout.contains("at_goal=true"),
        "the policy puts it in its bin:\n{stdout}"
    );
    assert_eq!(
        figure(&stdout, "demo_objects_placed_at_goal "),
        1.0,
        "{stdout}"
    );
    assert_no_chunk_refused_for_its_contents(&stdout);
}

/// The head-camera pixel of object `id` of the block-sorting scene `seed` of `config`, in a
/// 64x48 render (what `vca-sim-scene --resolution 64x48` takes clicks in).
fn click_at_64x48(config: &Path, seed: u64, id: u16) -> (f32, f32) {
    let robot = RobotConfig::load(config).unwrap();
    let mut scene = vca_sim_scene::scene::Scene::from_config(&robot).unwrap();
    vca_sim_scene::task::populate(
        &mut scene,
        &TaskSpec {
            kind: TaskKind::BlockSorting,
            variant: Variant::Basic,
            seed,
        },
    );
    let mut renderer = vca_sim_scene::service::Renderer::new(&scene, Some((64, 48)));
    let head = renderer.head();
    renderer.render(&mut scene, head).click_point(id).unwrap()
}

/// The same checkpoint in the lock-step evaluation: its chunks go through rt-core's own chunk
/// inbox built from the robot config, so a policy whose grippers leave [0, 1] is rejected there
/// as vca-rt rejects it, unless the policy's outputs are kept in the robot's ranges, which
/// PolicySource does with the same ActionBounds as vca-ml.
#[test]
fn the_eval_accepts_what_rt_core_accepts() {
    let dir = tempfile::tempdir().unwrap();
    let config = vca_test_support::sim_config::sim_config(dir.path());
    let robot = RobotConfig::load(&config).unwrap();
    let ckpt = dir.path().join("vca");
    home_checkpoint(&ckpt, &config, 1.02);
    let run = |bounds: ActionBounds| {
        let spec = TaskSpec {
            kind: TaskKind::BlockSorting,
            variant: Variant::Basic,
            seed: 1,
        };
        let mut sim = LockstepSim::new(&robot, &spec).unwrap();
        let policy = VcaPolicy::load(&ckpt, Some(tch::Device::Cpu)).unwrap();
        sim.set_source(Box::new(PolicySource::new(policy, "home", bounds)))
            .unwrap();
        let target = vca_sim_scene::task::choose_target(&sim.scene, 1);
        let (x, y) = sim.render_head().click_point(target).unwrap();
        sim.click(x, y).unwrap();
        sim.run_for(1.0);
        sim.rejected_chunks()
    };
    // Kept in the robot's ranges: every chunk accepted.
    assert_eq!(run(ActionBounds::from_config(&robot)), 0);
    // Grippers allowed to 1.1: the lock-step's inbox (rt-core's) rejects every chunk.
    let mut loose = ActionBounds::from_config(&robot);
    for (u, l) in loose.upper.iter_mut().zip(&loose.lower) {
        if *l == 0.0 {
            *u = 1.1;
        }
    }
    assert!(run(loose) >= 10, "out-of-range chunks must be rejected");
}
