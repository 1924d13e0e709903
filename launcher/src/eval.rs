//! `vca eval`: the experiment harness on the lock-step simulated clock. The scripted expert
//! runs in this process; a VCA or vanilla ACT checkpoint runs in the sibling binary
//! `vca-ml-eval` (it links libtorch, this binary does not), which takes the same arguments.
//! `vca pipeline` hands its arguments to `vca-ml-eval pipeline`.

use std::process::Command;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use vca_sim_scene::eval::cli::{EvalCommand, MaskKind, PolicyKind};
use vca_sim_scene::eval::{GROUND_TRUTH_MASKS, PolicyLabel, Report, harness};

/// A progress bar over `total` trials (hidden with `quiet`).
fn bar(total: usize, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:30} [{bar:30}] {pos}/{len} trials, ETA {eta}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar
}

/// Runs `vca eval` (`raw`: the arguments after `eval`, handed to vca-ml-eval unchanged).
pub(crate) fn run(cmd: &EvalCommand, raw: &[String]) -> Result<()> {
    if cmd.policy != PolicyKind::Expert {
        return sibling_ml_eval("eval", raw);
    }
    if cmd.masks == MaskKind::Tracker {
        bail!("--masks tracker feeds a VCA policy's masks; the scripted expert reads the scene");
    }
    let args = &cmd.eval;
    let plan = args.plan()?;
    let config = args
        .robot_config()
        .with_context(|| format!("loading {}", args.config.display()))?;
    let label = PolicyLabel::ground_truth(PolicyKind::Expert.label());
    println!(
        "eval: policy scripted expert (labelled scripted-expert); masks: {GROUND_TRUTH_MASKS}; \
         {} condition(s) x {} trials, seeds {}..{}",
        plan.conditions.len(),
        plan.trials,
        plan.seed,
        plan.seed + plan.trials as u64
    );
    let bar = bar(plan.conditions.len() * plan.trials, args.quiet);
    let experts = harness::experts(usize::from(cmd.jobs));
    let rows = harness::evaluate_on(&config, &plan, &label, experts, &mut |c, r| {
        bar.set_message(c.name());
        bar.inc(1);
        if r.outcome != vca_sim_scene::Outcome::Success {
            bar.println(format!(
                "{} seed {}: {} (target {})",
                c.name(),
                r.seed,
                r.outcome.name(),
                r.target
            ));
        }
    })?;
    bar.finish_and_clear();
    let report = Report { rows };
    print!("{}", report.table());
    for r in &report.rows {
        println!(
            "eval_{}_{}_wall_per_trial {:.2} s (simulated {:.1} s per trial)",
            r.policy,
            r.condition.column(),
            r.wall_s / r.trials.max(1) as f64,
            r.sim_s / r.trials.max(1) as f64
        );
        for l in r.command_lines() {
            println!("{l}");
        }
    }
    args.write(&report).context("writing --json/--csv")?;
    Ok(())
}

/// Runs `vca-ml-eval <sub> <raw...>` next to this binary and waits for it.
pub(crate) fn sibling_ml_eval(sub: &str, raw: &[String]) -> Result<()> {
    let exe = std::env::current_exe()?;
    let path = exe.with_file_name("vca-ml-eval");
    if !path.exists() {
        bail!(
            "{} is missing next to {}: build it with `scripts/cargo-torch build --release -p \
             vca-ml-eval --bin vca-ml-eval` (it links libtorch), or run it directly: \
             vca-ml-eval {sub} ...",
            path.display(),
            exe.display()
        );
    }
    let status = Command::new(&path)
        .arg(sub)
        .args(raw)
        .status()
        .with_context(|| format!("starting {}", path.display()))?;
    if !status.success() {
        bail!("vca-ml-eval {sub} failed: {status}");
    }
    Ok(())
}
