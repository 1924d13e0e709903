//! `vca eval --policy vca|act --checkpoint DIR` end to end: the launcher's `vca` (which does
//! not link libtorch) hands its arguments to the sibling `vca-ml-eval`, which loads the
//! checkpoint and runs the trials on the lock-step simulation. The checkpoints are freshly
//! initialised networks of the simulation's small configurations (what the policy does does
//! not matter here: the test checks the path and the report, not the success rate); and
//! `--jobs`, trials at once, on the committed trained checkpoint.

use std::path::{Path, PathBuf};
use std::process::Command;

use vca_ml_eval::configs::SimModel;
use vca_ml_worker::policy::vca::{NormStats, VcaPolicy};

/// `target/<profile>/` of this test binary (where `vca` and `vca-ml-eval` are built).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_owned()
}

/// The launcher's `vca`, built first when missing (a package's tests only get their own
/// package's binaries; the workspace's test run builds them all).
fn vca() -> PathBuf {
    let path = target_dir().join("vca");
    if !path.exists() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "-p", "vca-launcher", "--bin", "vca"])
            .status()
            .unwrap();
        assert!(status.success(), "building vca");
    }
    // vca finds vca-ml-eval next to itself: this package's binary, built for this test.
    assert_eq!(
        Path::new(env!("CARGO_BIN_EXE_vca-ml-eval"))
            .parent()
            .unwrap(),
        target_dir()
    );
    path
}

fn sim_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml")
}

/// A freshly initialised checkpoint of the simulation's small VCA (`masked`) or vanilla ACT
/// configuration in `dir`.
fn random_checkpoint(dir: &Path, masked: bool) {
    tch::manual_seed(3);
    let model = SimModel {
        chunk_size: 10,
        ..SimModel::default()
    };
    let mut config = model.config(masked).unwrap();
    config.device = "cpu".into();
    let stats = NormStats::identity(
        model.cameras.len(),
        model.proprio_dim as usize,
        model.action_dim as usize,
    );
    VcaPolicy::new(config, stats).unwrap().save(dir).unwrap();
}

/// Runs `vca eval --policy <policy> --checkpoint <ckpt>` for one trial of 2 simulated seconds
/// and returns the JSON report.
fn eval(policy: &str, ckpt: &Path, json: &Path) -> serde_json::Value {
    eval_with(
        policy,
        ckpt,
        json,
        &["--trials", "1", "--time-limit-s", "2"],
    )
}

/// [`eval`] with `args` instead of its trials and time limit.
fn eval_with(policy: &str, ckpt: &Path, json: &Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(vca())
        .args(["eval", "--policy", policy, "--checkpoint"])
        .arg(ckpt)
        .arg("--config")
        .arg(sim_config())
        .args(args)
        .args(["--query-every", "5"])
        .args(["--seed", "7", "--quiet", "--json"])
        .arg(json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "vca eval --policy {policy} failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("masks: simulator ground truth"), "{stdout}");
    assert!(stdout.contains("Success rate (%)"), "{stdout}");
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

/// Checks the report of one trial of `policy` (`VCA` or `ACT`).
fn check(report: &serde_json::Value, policy: &str, ckpt: &Path) {
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 1, "{report}");
    let row = &rows[0];
    assert_eq!(row["policy"], policy);
    assert_eq!(row["trials"], 1);
    assert_eq!(row["condition"]["kind"], "block-sorting");
    assert_eq!(row["condition"]["variant"], "basic");
    // The model id names the checkpoint (config name : directory).
    let dir = ckpt.file_name().unwrap().to_string_lossy();
    let model_id = row["model_id"].as_str().unwrap();
    assert!(model_id.ends_with(&format!(":{dir}")), "{model_id}");
    let n = |k: &str| row[k].as_u64().unwrap_or(0);
    assert_eq!(
        n("success")
            + n("bad_grasp")
            + n("handover_failure")
            + n("wrong_target")
            + n("misplacement"),
        1
    );
    // Vanilla ACT takes no target: wrong target does not apply (the paper's '-').
    assert_eq!(row["wrong_target"].is_null(), policy == "ACT");
    let trials = row["trial_results"].as_array().unwrap();
    assert_eq!(trials.len(), 1);
    let t = &trials[0];
    assert_eq!(t["seed"], 7);
    assert!(t["target"].as_u64().is_some_and(|v| v > 0), "{t}");
    assert!(
        [
            "success",
            "bad grasp",
            "handover failure",
            "wrong target",
            "misplacement"
        ]
        .contains(&t["outcome"].as_str().unwrap()),
        "{t}"
    );
    // A learned policy cannot say it is done: it runs to the time limit, every chunk accepted.
    assert_eq!(t["ran_to_limit"], true);
    assert!((t["sim_s"].as_f64().unwrap() - 2.0).abs() < 0.05, "{t}");
    assert_eq!(t["rejected_chunks"], 0);
}

#[test]
fn vca_eval_runs_a_vca_and_an_act_checkpoint_through_vca_ml_eval() {
    let dir = tempfile::tempdir().unwrap();
    for (policy, masked) in [("VCA", true), ("ACT", false)] {
        let ckpt = dir.path().join(format!("ckpt-{}", policy.to_lowercase()));
        random_checkpoint(&ckpt, masked);
        let json = dir.path().join(format!("{policy}.json"));
        let report = eval(&policy.to_lowercase(), &ckpt, &json);
        check(&report, policy, &ckpt);
    }
}

/// Trials run at once (`--jobs 2`: two threads, a copy of the policy each) give exactly the
/// trials of one at a time, in seed order. The committed trained checkpoint, so that the
/// chunks depend on what each trial's policy copy sees.
#[test]
fn trials_run_at_once_give_the_results_of_one_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/sim-vca-small-scene0");
    let trials = |jobs: &str| {
        let json = dir.path().join(format!("jobs{jobs}.json"));
        let args = ["--trials", "3", "--time-limit-s", "3", "--jobs", jobs];
        let report = eval_with("vca", &ckpt, &json, &args);
        report["rows"][0]["trial_results"].clone()
    };
    let (one, two) = (trials("1"), trials("2"));
    let seeds: Vec<u64> = two
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [7, 8, 9]);
    assert_eq!(one, two);
}
