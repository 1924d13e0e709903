//! `vca eval`'s hand-over to the sibling `vca-ml-eval` (the learned policies: it links
//! libtorch, `vca` does not): without it next to `vca`, `--policy vca|act` fails with a message
//! that says what is missing and how to build it. (The end-to-end run through vca-ml-eval is
//! ml-worker's `vca_eval_launcher` test: it needs libtorch.)

use std::process::Command;

#[test]
fn without_vca_ml_eval_beside_it_vca_eval_of_a_checkpoint_says_what_is_missing() {
    // A copy of vca alone in a folder: no vca-ml-eval beside it.
    let dir = tempfile::tempdir().unwrap();
    let vca = dir.path().join("vca");
    std::fs::copy(env!("CARGO_BIN_EXE_vca"), &vca).unwrap();
    for policy in ["vca", "act"] {
        let out = Command::new(&vca)
            .args([
                "eval",
                "--policy",
                policy,
                "--checkpoint",
                "runs/x",
                "--trials",
                "1",
            ])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{stderr}");
        let missing = dir.path().join("vca-ml-eval");
        assert!(
            stderr.contains(&format!("{} is missing next to", missing.display())),
            "{stderr}"
        );
        assert!(
            stderr.contains("scripts/cargo-torch build --release -p vca-ml-eval --bin vca-ml-eval"),
            "the message says how to build it: {stderr}"
        );
    }
    // --policy vca without a checkpoint is refused by the argument parser.
    let out = Command::new(&vca)
        .args(["eval", "--policy", "vca", "--trials", "1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--checkpoint"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
