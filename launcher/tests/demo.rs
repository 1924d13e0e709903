//! The main job end to end: `vca demo` brings up the simulated drives of both arms, `vca-rt`
//! and `vca-sim-scene` as separate processes over zenoh: a clicked block is sorted (one arm, and
//! one that needs a handover between the arms), and with the scripted motion every chunk is
//! accepted and executed, with the joints tracking the plan. Needs the sibling binaries
//! (`vca-rt`, `vca-sim-drives`, `vca-sim-scene`) built beside `vca`, as a workspace test run
//! does.

mod common;

use std::process::Command;

use common::{click_point, needs_handover, scene_for, siblings_built, sim_config};
use vca_test_support::figure;

/// The scripted session of the issue: the demo with the simulated tabletop and the scripted
/// expert; a click on a block's pixel in the head camera (what `vca prompt` sends), and the
/// block must end in the bin of its colour, through the real processes (drives on UDP CAN,
/// vca-rt, vca-sim-scene, zenoh).
#[test]
fn a_clicked_block_is_sorted_through_the_real_processes() {
    siblings_built(&["vca-rt", "vca-sim-drives", "vca-sim-scene"]);
    let dir = tempfile::tempdir().unwrap();
    let config = sim_config(dir.path());
    // The scene vca-sim-scene builds for seed 1 at the home pose, and a block whose bin is on
    // its own arm's side (one arm, no handover: the shortest pick).
    let mut scene = scene_for(&config, 1);
    let target = scene
        .objects
        .iter()
        .map(|o| o.id)
        .find(|&id| !needs_handover(&scene, id))
        .unwrap();
    let (x, y) = click_point(&mut scene, target);

    let out = Command::new(env!("CARGO_BIN_EXE_vca"))
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args(["--seed", "1", "--fps", "2", "--duration-s", "50"])
        // The operator console comes up too (vca-console next to vca, built by the workspace
        // build), on any free port.
        .args(["--console-bind", "127.0.0.1:0"])
        .arg("--click")
        .arg(format!("{x},{y}"))
        .arg("--exit-after-place")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "vca demo failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("masks: simulator ground truth; policy: scripted expert"),
        "{stdout}"
    );
    assert!(
        stdout.contains("console: http://127.0.0.1:"),
        "the demo prints the console's URL:\n{stdout}"
    );
    assert!(
        stdout.contains(&format!("event prompt class=0 object={target}")),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("event grasped object={target}")),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("released object={target}")) && stdout.contains("at_goal=true"),
        "{stdout}"
    );
    assert_eq!(
        figure(&stdout, "demo_objects_placed_at_goal "),
        1.0,
        "{stdout}"
    );
    assert_eq!(figure(&stdout, "demo_chunks_rejected "), 0.0, "{stdout}");
}

#[test]
fn the_demo_executes_every_chunk_on_the_simulated_arms() {
    siblings_built(&["vca-rt", "vca-sim-drives"]);
    let dir = tempfile::tempdir().unwrap();
    let config = sim_config(dir.path());

    let out = Command::new(env!("CARGO_BIN_EXE_vca"))
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args([
            "--no-console",
            "--policy",
            "scripted-motion",
            "--duration-s",
            "4",
            "--gap-ms",
            "300",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "vca demo failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sent = figure(&stdout, "demo_chunks_sent ");
    let accepted = figure(&stdout, "demo_chunks_accepted ");
    assert!(sent >= 10.0, "{stdout}");
    // The last chunk may still be in flight when the demo stops.
    assert!(accepted >= sent - 1.0, "{stdout}");
    assert_eq!(figure(&stdout, "demo_chunks_rejected "), 0.0, "{stdout}");
    assert!(
        figure(&stdout, "demo_max_tracking_error ") < 0.05,
        "{stdout}"
    );
}

/// A block whose bin is on the other arm's side: the picking arm hands it over in the air and
/// the other arm places it, through the real processes. The scripted expert flags its chunks as
/// a handover during the handover phase, so rt-core's arm-distance check lets the wrists and
/// tools meet (at the handover minimum) instead of holding the arms apart.
#[test]
fn a_block_that_needs_a_handover_ends_in_its_bin_through_the_real_processes() {
    siblings_built(&["vca-rt", "vca-sim-drives", "vca-sim-scene"]);
    let dir = tempfile::tempdir().unwrap();
    let config = sim_config(dir.path());
    let mut scene = scene_for(&config, 1);
    let target = scene
        .objects
        .iter()
        .map(|o| o.id)
        .find(|&id| needs_handover(&scene, id))
        .expect("seed 1 has a block that needs a handover");
    let (x, y) = click_point(&mut scene, target);
    let out = Command::new(env!("CARGO_BIN_EXE_vca"))
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args([
            "--seed",
            "1",
            "--fps",
            "2",
            "--duration-s",
            "90",
            "--no-console",
        ])
        .arg("--click")
        .arg(format!("{x},{y}"))
        .arg("--exit-after-place")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "vca demo failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(&format!("event grasped object={target}")),
        "{stdout}"
    );
    let handed = stdout
        .lines()
        .find(|l| l.contains(&format!("event handed_over object={target} ")))
        .unwrap_or_else(|| panic!("no handover of {target}:\n{stdout}"));
    let taker = handed.rsplit("to=").next().unwrap().trim();
    let released = stdout
        .lines()
        .find(|l| l.contains(&format!("released object={target} ")))
        .unwrap_or_else(|| panic!("{target} never released:\n{stdout}"));
    assert!(
        released.contains(&format!("arm={taker} ")) && released.contains("at_goal=true"),
        "placed by the taking arm, in its bin: {released}\n{stdout}"
    );
    assert_eq!(
        figure(&stdout, "demo_objects_placed_at_goal "),
        1.0,
        "{stdout}"
    );
    assert_eq!(figure(&stdout, "demo_chunks_rejected "), 0.0, "{stdout}");
}

/// The target queue end to end (`[policy] targets = "queue"`): three blocks clicked at once, as
/// classes 0, 1 and 2, through the real processes. The scripted expert works them in click
/// order, the next one starting when the arms rest at home after the one before (the rule
/// vca-ml applies to a learned policy), and all three end in their bins in that order.
#[test]
fn three_clicked_blocks_are_sorted_in_click_order_through_the_queue() {
    siblings_built(&["vca-rt", "vca-sim-drives", "vca-sim-scene"]);
    let dir = tempfile::tempdir().unwrap();
    let config = sim_config(dir.path());
    let text = std::fs::read_to_string(&config).unwrap();
    assert!(text.contains("targets = \"last\""));
    std::fs::write(
        &config,
        text.replace("targets = \"last\"", "targets = \"queue\""),
    )
    .unwrap();
    let mut scene = scene_for(&config, 1);
    // One-arm picks first (the shortest), in reverse scene order so that click order is not
    // scene order.
    let mut ids: Vec<u16> = scene.objects.iter().map(|o| o.id).rev().collect();
    ids.sort_by_key(|&id| needs_handover(&scene, id));
    let order: Vec<u16> = ids.into_iter().take(3).collect();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vca"));
    cmd.arg("demo").arg("--config").arg(&config).args([
        "--seed",
        "1",
        "--fps",
        "2",
        "--duration-s",
        "200",
        "--no-console",
    ]);
    for &id in &order {
        let (x, y) = click_point(&mut scene, id);
        cmd.arg("--click").arg(format!("{x},{y}"));
    }
    let out = cmd.arg("--exit-after-place").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "vca demo failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (class, id) in order.iter().enumerate() {
        let expected = if class == 0 {
            format!("event prompt class=0 object={id}")
        } else {
            format!("event queued class={class} object={id} ahead={class}")
        };
        assert!(stdout.contains(&expected), "no {expected:?}:\n{stdout}");
    }
    let placed: Vec<u16> = stdout
        .lines()
        .filter(|l| l.contains("event released object=") && l.contains("at_goal=true"))
        .map(|l| {
            l.split("object=")
                .nth(1)
                .unwrap()
                .split(' ')
                .next()
                .unwrap()
                .parse()
                .unwrap()
        })
        .collect();
    assert_eq!(placed, order, "sorted in click order:\n{stdout}");
    // Each next target began when the one before was done (the arms at rest at home).
    for (class, next) in [(0, "1"), (1, "2")] {
        let done = format!("event target_done class={class} why=Rested next={next}");
        assert!(stdout.contains(&done), "no {done:?}:\n{stdout}");
    }
    assert_eq!(
        figure(&stdout, "demo_objects_placed_at_goal "),
        3.0,
        "{stdout}"
    );
    assert_eq!(figure(&stdout, "demo_chunks_rejected "), 0.0, "{stdout}");
}
