//! An operator's session across the real processes (the simulated drives of both arms on UDP
//! CAN, `vca-rt`, `vca-sim-scene`, zenoh), this test being the operator on the bus (Enable,
//! heartbeats, prompts as the console sends them):
//! - a reset mid-reach sends the arms home and leaves the block where it was (not carried, not
//!   in a bin: a click on its old pixel still finds it on the table);
//! - a second prompt after the first pick (the arms back home) sorts the next block.

mod common;

use std::time::Duration;

use common::{SimRig, needs_handover};

/// Rad (and gripper strokes): a commanded position that moved by more than this has moved.
const MOVED: f32 = 1e-3;

#[test]
fn a_reset_mid_reach_sends_the_arms_home_and_leaves_the_block() {
    let mut rig = SimRig::start(1, 2.0);
    let target = rig
        .scene
        .objects
        .iter()
        .map(|o| o.id)
        .find(|&id| !needs_handover(&rig.scene, id))
        .unwrap();
    let base = rig.command().expect("rt-core publishes its commands");
    let sent = rig.click_object(target);
    rig.wait_event(Duration::from_secs(20), |l| {
        l == format!("prompt class=0 object={target}")
    })
    .unwrap_or_else(|| panic!("the click was not taken: {:?}", rig.log));
    // Mid-reach: the arm has started towards the block...
    let mut moved = false;
    for _ in 0..3000 {
        if rig.first_motion_after(sent, &base, MOVED).is_some() {
            moved = true;
            break;
        }
        rig.check_alive();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(moved, "the arm never moved after the click: {:?}", rig.log);
    std::thread::sleep(Duration::from_millis(500));
    // ...and has not reached it yet.
    let early = rig.drain_events();
    assert!(
        !early.iter().any(|l| l.starts_with("grasped")),
        "grasped before the reset (not mid-reach): {early:?}"
    );
    let away = rig.distance_from_home();
    assert!(
        away > 0.01,
        "the arm left home before the reset: {away} rad"
    );
    rig.reset();
    rig.wait_event(Duration::from_secs(20), |l| l == "reset class=0")
        .unwrap_or_else(|| panic!("the reset was not taken: {:?}", rig.log));
    // Home: measured within 10 mrad of the home pose (grippers: 0.01 stroke), commands at rest.
    let home = rig.home.clone();
    rig.wait_for(Duration::from_secs(40), "the arms back home", |s| {
        s.at_rest_home(&home, 0.01)
    });
    rig.drain_events();
    let touched: Vec<&String> = rig
        .log
        .iter()
        .filter(|l| {
            l.contains(&format!("object={target} ")) || l.ends_with(&format!("object={target}"))
        })
        .filter(|l| {
            l.starts_with("grasped") || l.starts_with("released") || l.starts_with("handed_over")
        })
        .collect();
    assert!(touched.is_empty(), "the block was taken: {touched:?}");
    // The block is where it was: its old pixel still shows it, on the table (the expert takes a
    // prompt only for an object on the table).
    rig.click_object(target);
    let again = rig.wait_event(Duration::from_secs(20), |l| l.starts_with("prompt class=0"));
    assert_eq!(
        again.as_deref(),
        Some(format!("prompt class=0 object={target}").as_str()),
        "{:?}",
        rig.log
    );
    rig.reset();
}

#[test]
fn a_second_prompt_after_the_first_pick_sorts_the_next_block() {
    let mut rig = SimRig::start(1, 2.0);
    let blocks: Vec<u16> = rig
        .scene
        .objects
        .iter()
        .map(|o| o.id)
        .filter(|&id| !needs_handover(&rig.scene, id))
        .take(2)
        .collect();
    assert_eq!(blocks.len(), 2, "seed 1 has two blocks for one arm each");
    let home = rig.home.clone();
    for &block in &blocks {
        // The operator clicks once the arms are back home from the previous pick.
        rig.wait_for(Duration::from_secs(60), "the arms at rest at home", |s| {
            s.at_rest_home(&home, 0.01)
        });
        rig.click_object(block);
        rig.wait_event(Duration::from_secs(20), |l| l.starts_with("prompt class=0"))
            .filter(|l| *l == format!("prompt class=0 object={block}"))
            .unwrap_or_else(|| panic!("the click on {block} was not taken: {:?}", rig.log));
        let released = rig
            .wait_event(Duration::from_secs(120), |l| {
                l.starts_with(&format!("released object={block} "))
            })
            .unwrap_or_else(|| {
                let s = rig.status();
                panic!(
                    "{block} was never released: {:?}; rt-core {:?}, arm-distance holds {}, \
                     workspace holds {}",
                    rig.log, s.state, s.arm_distance_holds, s.workspace_holds
                )
            });
        assert!(
            released.contains("at_goal=true"),
            "{released}; {:?}",
            rig.log
        );
    }
    // Each block was grasped once, and nothing else was.
    let grasps: Vec<&String> = rig
        .log
        .iter()
        .filter(|l| l.starts_with("grasped"))
        .collect();
    assert_eq!(grasps.len(), 2, "{grasps:?}");
    for (g, b) in grasps.iter().zip(&blocks) {
        assert!(g.starts_with(&format!("grasped object={b} ")), "{g}");
    }
}
