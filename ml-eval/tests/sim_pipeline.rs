//! The learning pipeline in simulation at toy scale, end to end through `vca-ml-eval`: expert
//! episodes recorded as MCAP, VCA and vanilla ACT trained on them, both evaluated on the
//! lock-step simulation (the episodes with a reset mid-reach); then `vca-ml-eval eval` on the VCA
//! checkpoint with --json/--csv, the reset probe among its conditions. The
//! toy policies' success rate may be anything (it is usually 0): the test checks the report's
//! structure, that every learned-policy trial ran to its time limit, and that the categories
//! add up.

use std::path::Path;
use std::process::Command;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_vca-ml-eval")
}

fn sim_config() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/sim.toml")
        .display()
        .to_string()
}

fn run(args: &[&str]) -> String {
    let out = Command::new(bin()).args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "vca-ml-eval {args:?} failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// Checks one report row (JSON) of a learned policy.
fn check_learned_row(row: &serde_json::Value, policy: &str, time_limit_s: f64) {
    assert_eq!(row["policy"], policy);
    let n = |k: &str| row[k].as_u64().unwrap_or(0);
    assert_eq!(
        n("success")
            + n("bad_grasp")
            + n("handover_failure")
            + n("wrong_target")
            + n("misplacement")
            + n("not_home")
            + n("taken"),
        n("trials")
    );
    assert_eq!(row["wrong_target"].is_null(), policy == "ACT");
    let trials = row["trial_results"].as_array().unwrap();
    assert_eq!(trials.len() as u64, n("trials"));
    let reset = row["condition"]["probe"] == "reset";
    for t in trials {
        assert_eq!(t["ran_to_limit"], true);
        let s = t["sim_s"].as_f64().unwrap();
        if reset {
            // The reset 0.5..2.5 s after the click, then 10 s to return home.
            assert!((10.5..=12.55).contains(&s), "{s}");
            let outcome = t["outcome"].as_str().unwrap();
            assert!(
                ["success", "not home", "taken"].contains(&outcome),
                "{outcome}"
            );
        } else {
            assert!((s - time_limit_s).abs() < 0.05, "{s}");
        }
        // Every chunk came from the network and was accepted.
        assert_eq!(t["rejected_chunks"], 0);
    }
}

#[test]
fn the_toy_pipeline_records_trains_and_evaluates_both_policies() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = sim_config();
    let stdout = run(&[
        "pipeline",
        "--config",
        &config,
        "--out",
        out.to_str().unwrap(),
        "--episodes",
        "2",
        "--reset-fraction",
        "1",
        "--frame-every",
        "10",
        "--resolution",
        "32x24",
        "--chunk-size",
        "10",
        "--steps",
        "20",
        "--batch-size",
        "4",
        "--val-fraction",
        "0",
        "--trials",
        "1",
        "--time-limit-s",
        "2",
        "--query-every",
        "5",
        "--threads",
        "1",
        "--no-expert",
        "--quiet",
    ]);
    assert!(stdout.contains("Success rate (%)"), "{stdout}");
    assert!(
        stdout.contains("collected 2 episodes (2 successful, 2 with a reset mid-reach"),
        "{stdout}"
    );
    assert!(stdout.contains("train_step_vca"), "{stdout}");
    let collect: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("episodes/collect.json")).unwrap())
            .unwrap();
    for e in collect["episodes"].as_array().unwrap() {
        let after = e["reset_after_ticks"].as_u64().unwrap();
        assert!((25..=125).contains(&after), "{after}");
    }
    let episodes: Vec<_> = std::fs::read_dir(out.join("episodes"))
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert_eq!(episodes.len(), 2);
    for ckpt in ["vca", "act"] {
        assert!(out.join(ckpt).join("model.safetensors").is_file(), "{ckpt}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    check_learned_row(&rows[0], "VCA", 2.0);
    check_learned_row(&rows[1], "ACT", 2.0);
    assert!(
        std::fs::read_to_string(out.join("table.txt"))
            .unwrap()
            .contains("Wrong target")
    );
    // A second pipeline into the same folder refuses to mix the episodes.
    let again = Command::new(bin())
        .args([
            "pipeline",
            "--config",
            &config,
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--episodes", "1", "--quiet"])
        .output()
        .unwrap();
    assert!(!again.status.success());

    // The eval subcommand on the VCA checkpoint, two conditions, with both files.
    let json = dir.path().join("eval.json");
    let csv = dir.path().join("eval.csv");
    let stdout = run(&[
        "eval",
        "--policy",
        "vca",
        "--checkpoint",
        out.join("vca").to_str().unwrap(),
        "--config",
        &config,
        "--condition",
        "basic,black-block,basic+reset",
        "--trials",
        "1",
        "--time-limit-s",
        "1",
        "--query-every",
        "5",
        "--json",
        json.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(stdout.contains("masks: simulator ground truth"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for r in rows {
        check_learned_row(r, "VCA", 1.0);
    }
    assert_eq!(rows[1]["condition"]["variant"], "black-block");
    assert_eq!(rows[2]["condition"]["probe"], "reset");
    assert!(
        stdout.contains("basic+reset") && stdout.contains("Not home"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(csv.contains(",basic+reset,"), "{csv}");
    // The ACT checkpoint is refused as --policy vca.
    let wrong = Command::new(bin())
        .args(["eval", "--policy", "vca", "--checkpoint"])
        .arg(out.join("act"))
        .args(["--config", &config, "--trials", "1", "--quiet"])
        .output()
        .unwrap();
    assert!(!wrong.status.success());
}

/// The toy pipeline's arguments, VCA only, into `out`.
fn toy_args(out: &Path, config: &str, steps: &str) -> Vec<String> {
    [
        "pipeline",
        "--config",
        config,
        "--out",
        out.to_str().unwrap(),
        "--episodes",
        "2",
        "--frame-every",
        "10",
        "--resolution",
        "32x24",
        "--chunk-size",
        "10",
        "--steps",
        steps,
        "--batch-size",
        "4",
        "--val-fraction",
        "0.5",
        "--curve-every",
        "10",
        "--curve-trials",
        "1",
        "--trials",
        "1",
        "--time-limit-s",
        "1",
        "--query-every",
        "5",
        "--threads",
        "1",
        "--no-expert",
        "--no-act",
        "--quiet",
    ]
    .map(String::from)
    .to_vec()
}

fn curve_steps(out: &Path) -> Vec<u64> {
    let csv = std::fs::read_to_string(out.join("vca/curve.csv")).unwrap();
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

fn run_strings(args: &[String]) -> String {
    run(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

fn fails(args: &[String]) -> String {
    let out = Command::new(bin()).args(args).output().unwrap();
    assert!(!out.status.success(), "{args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn the_pipeline_draws_its_learning_curve_and_resumes_each_phase() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = sim_config();
    // An interrupted collection is recorded again.
    std::fs::create_dir_all(out.join("episodes.partial")).unwrap();
    std::fs::write(out.join("episodes.partial/stale.mcap"), b"cut off").unwrap();
    let first = toy_args(&out, &config, "20");
    let stdout = run_strings(&first);
    assert!(stdout.contains("collected 2 episodes"), "{stdout}");
    assert!(stdout.contains("seeds: collection 0..2, evaluation 1000000..1000001"));
    assert!(!out.join("episodes.partial").exists());
    assert!(!out.join("episodes/stale.mcap").exists());
    assert!(out.join("episodes/collect.json").is_file());
    // A point at 10 steps (the curve's evaluation), one at 20 (the final one).
    assert_eq!(curve_steps(&out), [10, 20]);
    assert!(stdout.contains("curve VCA step 10 val_l1 "), "{stdout}");
    let png = std::fs::read(out.join("curve.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
    for phase in ["collect", "train_vca", "curve_vca", "eval", "total"] {
        assert!(
            stdout.contains(&format!("pipeline_{phase}_wall ")),
            "{phase}: {stdout}"
        );
    }

    // Without --resume the folder is refused; with other settings --resume names them.
    assert!(fails(&first).contains("--resume"));
    let mut other_chunk = toy_args(&out, &config, "30");
    other_chunk.push("--resume".into());
    let i = other_chunk
        .iter()
        .position(|a| a == "--chunk-size")
        .unwrap();
    other_chunk[i + 1] = "12".into();
    let e = fails(&other_chunk);
    assert!(e.contains("chunk_size"), "{e}");
    let mut other_episodes = toy_args(&out, &config, "30");
    other_episodes.push("--resume".into());
    let i = other_episodes
        .iter()
        .position(|a| a == "--episodes")
        .unwrap();
    other_episodes[i + 1] = "3".into();
    let e = fails(&other_episodes);
    assert!(e.contains("(episodes)"), "{e}");

    let mut late_decay = toy_args(&out, &config, "30");
    late_decay.extend(["--resume", "--lr-decay-from", "30"].map(String::from));
    let e = fails(&late_decay);
    assert!(
        e.contains("--lr-decay-from 30: expected a step before --steps (30)"),
        "{e}"
    );

    // Resumed to 30 steps with the rates decayed from step 25 on (a decay not begun may be
    // set): the collection is reused, training continues at 20, the curve keeps its points and
    // gains one at 30.
    let mut resumed = toy_args(&out, &config, "30");
    resumed.extend(["--resume", "--lr-decay-from", "25"].map(String::from));
    let stdout = run_strings(&resumed);
    assert!(
        stdout.contains("reused the collection of 2 episodes"),
        "{stdout}"
    );
    assert!(stdout.contains("(resumed at step 20)"), "{stdout}");
    assert_eq!(curve_steps(&out), [10, 20, 30]);
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("vca/train_state.json")).unwrap())
            .unwrap();
    assert_eq!(state["step"], 30);
    assert_eq!(state["history"].as_array().unwrap().len(), 30);
    assert_eq!(
        state["train"]["lr_decay"],
        serde_json::json!({"from": 25, "to": 30})
    );
    // The decay has shaped steps 25..30: stretching it to 40 would change them.
    let mut stretched = toy_args(&out, &config, "40");
    stretched.extend(["--resume", "--lr-decay-from", "25"].map(String::from));
    let e = fails(&stretched);
    assert!(e.contains("train.lr_decay (begun already)"), "{e}");
}
