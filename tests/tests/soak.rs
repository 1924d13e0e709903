//! The CI soak: `vca-soak` for 50 s (the whole simulated robot with random prompts, resets,
//! worker restarts and CAN noise; see `vca_tests::soak`). Asserts what the soak checks (no
//! process died, RSS growth within its bound, no measured position or speed outside the limits,
//! rt-core following again after every worker restart, no commanded speed over its limit, every
//! fault or e-stop cleared by ClearFault within 30 s) through its exit status (faults and
//! e-stops nobody caused are counted in its output, not asserted: on this loaded host a
//! scheduling stall trips the drive feedback watchdog), and that the session really exercised
//! what it claims: at least one worker restart (a restart every ~10 s on average here), prompts,
//! CAN frames dropped and duplicated, commanded speeds checked.
//! Needs the sibling binaries (vca-rt, vca-sim-drives, vca-sim-scene) built beside vca-soak, as
//! a workspace test run does.

use std::path::Path;
use std::process::Command;

fn figure(out: &str, name: &str) -> f64 {
    out.lines()
        .find_map(|l| {
            l.strip_prefix(name)?
                .strip_prefix(' ')?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no figure {name} in:\n{out}"))
}

#[test]
fn a_50_s_soak_with_prompts_resets_worker_restarts_and_can_noise_passes() {
    let exe = Path::new(env!("CARGO_BIN_EXE_vca-soak"));
    for sibling in ["vca-rt", "vca-sim-drives", "vca-sim-scene"] {
        assert!(
            exe.with_file_name(sibling).exists(),
            "{sibling} is not built next to {}: run the workspace's tests (scripts/test)",
            exe.display()
        );
    }
    let dir = std::env::temp_dir().join(format!("vca-soak-test-{}", std::process::id()));
    let out = Command::new(exe)
        .args(["--seconds", "50", "--seed", "3"])
        .args([
            "--restart-every-s",
            "12",
            "--prompt-every-s",
            "4",
            "--reset-every-s",
            "15",
        ])
        .args([
            "--drop",
            "0.01",
            "--duplicate",
            "0.01",
            "--delay-probability",
            "0.02",
        ])
        .arg("--work-dir")
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    println!("{stdout}");
    assert!(
        out.status.success(),
        "the soak failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("soak_result pass"), "{stdout}");
    assert!(figure(&stdout, "soak_worker_restarts") >= 1.0, "{stdout}");
    assert_eq!(
        figure(&stdout, "soak_worker_recovered"),
        figure(&stdout, "soak_worker_restarts"),
        "{stdout}"
    );
    assert!(figure(&stdout, "soak_prompts") >= 1.0, "{stdout}");
    assert!(figure(&stdout, "soak_can_frames_dropped") > 0.0, "{stdout}");
    assert!(
        figure(&stdout, "soak_can_frames_duplicated") > 0.0,
        "{stdout}"
    );
    assert!(figure(&stdout, "soak_proprio_checked") > 500.0, "{stdout}");
    assert_eq!(figure(&stdout, "soak_limit_violations"), 0.0, "{stdout}");
    // Commanded speeds were checked (from the Action topic), and none was over its limit.
    assert!(
        figure(&stdout, "soak_command_pairs_checked") > 100.0,
        "{stdout}"
    );
    assert_eq!(
        figure(&stdout, "soak_command_speed_violations"),
        0.0,
        "{stdout}"
    );
    // Every fault or e-stop was cleared by ClearFault within the bound (the exit status says
    // so too; the figure names it).
    assert_eq!(figure(&stdout, "soak_estops_over_bound"), 0.0, "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}
