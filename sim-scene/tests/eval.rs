//! The experiment harness: the scripted expert on basic block sorting at 100%, the JSON and
//! CSV reports parse and their categories add up, a policy that cannot say it is done runs
//! every trial to its time limit and is judged as the paper's baseline ('-' wrong target),
//! expert episodes recorded through the recorder read back as a training dataset, and the reset
//! probe: the expert returns home on a reset mid-reach, a policy that keeps reaching is judged
//! not home, and reset episodes record the reset, the empty mask and the wait at home.

use std::path::Path;

use vca_recorder::dataset::{Dataset, DatasetOptions};
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::cli::EvalArgs;
use vca_sim_scene::eval::collect::{self, CollectConfig};
use vca_sim_scene::eval::harness::Probe;
use vca_sim_scene::eval::report::CSV_HEADER;
use vca_sim_scene::eval::{
    ChunkSource, Condition, EvalPlan, Observation, PolicyLabel, Report, SourceError, TrialConfig,
    View, harness,
};
use vca_sim_scene::task::{Outcome, TaskKind, Variant};

fn config() -> RobotConfig {
    RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml")).unwrap()
}

/// Trials: `VCA_SIM_TRIALS` (the slow tier sets 100), else 20, the CI figure (the
/// simulation's crates are optimised in debug builds too: the root Cargo.toml's
/// `[profile.dev.package.*]`).
fn trials() -> usize {
    std::env::var("VCA_SIM_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
}

fn label(name: &str) -> PolicyLabel {
    PolicyLabel::ground_truth(name)
}

fn basic() -> Condition {
    Condition::task(TaskKind::BlockSorting, Variant::Basic)
}

/// Checks the JSON and CSV forms against the rows: they parse, and per row the categories add
/// up to the trials.
fn check_files(report: &Report) {
    let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), report.rows.len());
    for (j, r) in rows.iter().zip(&report.rows) {
        let n = |k: &str| j[k].as_u64().unwrap_or(0);
        assert_eq!(n("trials") as usize, r.trials);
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
        assert_eq!(j["trial_results"].as_array().unwrap().len(), r.trials);
        assert_eq!(j["wrong_target"].is_null(), !r.targeted);
        assert_eq!(j["condition"]["kind"], r.condition.kind.name());
    }
    let csv = report.to_csv();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header, CSV_HEADER.split(',').collect::<Vec<_>>());
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let mut count = 0;
    for (line, r) in lines.zip(&report.rows) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), header.len(), "{line}");
        let n = |name: &str| -> usize {
            match cells[col(name)] {
                "-" => 0,
                v => v.parse().unwrap(),
            }
        };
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
        assert_eq!(n("trials"), r.trials);
        assert_eq!(cells[col("wrong_target")] == "-", !r.targeted);
        let pct: f64 = cells[col("success_pct")].parse().unwrap();
        assert!((pct - r.success_pct).abs() < 0.01);
        count += 1;
    }
    assert_eq!(count, report.rows.len());
}

/// The cells of the table's row `label`, trimmed.
fn cells(table: &str, label: &str) -> Vec<String> {
    let line = table
        .lines()
        .find(|l| l.starts_with(label))
        .unwrap_or_else(|| panic!("no row {label} in\n{table}"));
    line.split('|')
        .skip(1)
        .map(|c| c.trim().to_owned())
        .collect()
}

#[test]
fn the_expert_sorts_every_block_of_the_basic_condition() {
    let cfg = config();
    let n = trials();
    let plan = EvalPlan {
        conditions: vec![basic()],
        trials: n,
        seed: 0,
        trial: TrialConfig::default(),
    };
    let mut seen = 0;
    let rows = harness::evaluate(&cfg, &plan, &label("expert"), None, &mut |c, r| {
        assert_eq!(*c, basic());
        assert!(
            !r.ran_to_limit,
            "seed {}: the expert did not finish",
            r.seed
        );
        seen += 1;
    })
    .unwrap();
    assert_eq!(seen, n);
    let report = Report { rows };
    let row = &report.rows[0];
    assert_eq!(row.trials, n);
    assert_eq!(row.success, n, "{}", report.table());
    assert_eq!(row.success_pct, 100.0);
    assert_eq!(row.wrong_target, Some(0));
    assert_eq!(row.model_id, "scripted-expert");
    // The seeds are the plan's, in order, and each click hit its target.
    for (i, t) in row.trial_results.iter().enumerate() {
        assert_eq!(t.seed, i as u64);
        assert_eq!(t.first_grasped, Some(t.target));
    }
    let table = report.table();
    assert_eq!(cells(&table, "Success rate (%)"), ["100"], "{table}");
    assert_eq!(cells(&table, "Wrong target"), ["0"], "{table}");
    check_files(&report);
}

#[test]
fn trials_shared_among_threads_give_the_one_thread_results_in_seed_order() {
    let cfg = config();
    let plan = EvalPlan {
        conditions: vec![
            basic(),
            Condition::parse_list(TaskKind::BlockSorting, "basic+reset").unwrap()[0],
        ],
        trials: 6,
        seed: 40,
        trial: TrialConfig::default(),
    };
    let one = harness::evaluate(&cfg, &plan, &label("expert"), None, &mut |_, _| {}).unwrap();
    let mut seen = Vec::new();
    let three = harness::evaluate_on(
        &cfg,
        &plan,
        &label("expert"),
        vec![None, None, None],
        &mut |c, r| seen.push((c.name(), r.seed)),
    )
    .unwrap();
    assert_eq!(one.len(), 2);
    for (a, b) in one.iter().zip(&three) {
        assert_eq!(a.trial_results, b.trial_results, "{:?}", a.condition);
        assert_eq!((a.success, a.trials), (b.success, b.trials));
        let seeds: Vec<u64> = b.trial_results.iter().map(|t| t.seed).collect();
        assert_eq!(seeds, (40..46).collect::<Vec<_>>());
    }
    // Every trial was reported once, each condition's before the next one's.
    assert_eq!(seen.len(), 12);
    assert!(
        seen[..6].iter().all(|(c, _)| *c == basic().name()),
        "{seen:?}"
    );
    let mut reported: Vec<u64> = seen[6..].iter().map(|&(_, s)| s).collect();
    reported.sort_unstable();
    assert_eq!(reported, (40..46).collect::<Vec<_>>());
    assert!(matches!(
        harness::evaluate_on(&cfg, &plan, &label("expert"), vec![], &mut |_, _| {}),
        Err(harness::EvalError::NoSource)
    ));
}

/// A policy that takes no target and cannot say it is done: it holds the arms where they are
/// and renders the head camera at 32x24 (to exercise the views path).
#[derive(Debug, Default)]
struct Holder {
    chunks: usize,
    frames_seen: usize,
}

impl ChunkSource for Holder {
    fn model_id(&self) -> String {
        "holder".into()
    }
    fn takes_target(&self) -> bool {
        false
    }
    fn views(&self) -> Vec<View> {
        vec![View {
            camera: "head".into(),
            width: 32,
            height: 24,
        }]
    }
    fn chunk_len(&self) -> usize {
        10
    }
    fn on_prompt(&mut self, _: &Observation<'_>, _: u16) -> Result<(), SourceError> {
        Ok(())
    }
    fn on_reset(&mut self, _: &Observation<'_>) {}
    fn update(&mut self, obs: &Observation<'_>) {
        assert!(obs.frames.is_empty());
        assert_eq!(obs.proprio.len(), 29);
    }
    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError> {
        self.chunks += 1;
        if let [f] = obs.frames {
            assert_eq!((f.width, f.height), (32, 24));
            self.frames_seen += 1;
        }
        let row: Vec<f32> = obs.measured.iter().map(|&v| v as f32).collect();
        Ok(row.repeat(10))
    }
    fn is_idle(&self) -> Option<bool> {
        None
    }
}

#[test]
fn a_policy_without_target_runs_to_the_time_limit_and_is_judged_as_the_baseline() {
    let cfg = config();
    let args = EvalArgs {
        config: "config/sim.toml".into(),
        task: "block-sorting".into(),
        condition: "basic,dark-plaid".into(),
        trials: 2,
        seed: 40,
        time_limit_s: 1.0,
        idle_s: 0.2,
        query_every: 5,
        latency_ms: 0.0,
        aggregator: None,
        json: None,
        csv: None,
        quiet: true,
    };
    let plan = args.plan().unwrap();
    assert_eq!(plan.conditions.len(), 2);
    let source: Box<dyn ChunkSource> = Box::<Holder>::default();
    let rows = harness::evaluate(&cfg, &plan, &label("ACT"), Some(source), &mut |_, r| {
        assert!(r.ran_to_limit);
        assert!((r.sim_s - 1.0).abs() < 0.05, "{}", r.sim_s);
    })
    .unwrap();
    let report = Report { rows };
    for r in &report.rows {
        assert_eq!(r.trials, 2);
        assert!(!r.targeted);
        assert_eq!(r.wrong_target, None);
        // Holding still grasps nothing.
        assert_eq!(r.bad_grasp, 2);
        assert_eq!(r.model_id, "holder");
    }
    assert_eq!(report.rows[1].condition.variant, Variant::DarkPlaid);
    let table = report.table();
    assert_eq!(cells(&table, "Wrong target"), ["-", "-"], "{table}");
    assert_eq!(cells(&table, "Bad grasp"), ["2", "2"], "{table}");
    check_files(&report);
    assert!(Condition::parse_list(TaskKind::BlockSorting, "square-rings").is_err());
    assert_eq!(
        Condition::parse_list(TaskKind::RingPlacement, "all")
            .unwrap()
            .len(),
        5
    );
}

#[test]
fn expert_episodes_read_back_as_a_training_dataset() {
    let cfg = config();
    let dir = tempfile::tempdir().unwrap();
    let cc = CollectConfig {
        condition: basic(),
        episodes: 1,
        seed: 5,
        resolution: (32, 24),
        frame_every: 2,
        time_limit_s: 40.0,
        dir: dir.path().join("episodes"),
        fixed_scene: None,
        perturb: Default::default(),
        reset_fraction: 0.0,
    };
    let recorded = collect::collect(&cfg, &cc, &mut |_| {}).unwrap();
    assert_eq!(recorded.len(), 1);
    let r = &recorded[0];
    assert_eq!(r.outcome, Outcome::Success);
    assert!(r.file.extension().is_some_and(|x| x == "mcap"));
    assert!(collect::has_episodes(&cc.dir));
    let data = Dataset::open(
        &cc.dir,
        DatasetOptions {
            cameras: vec!["head".into(), "wrist_left".into(), "wrist_right".into()],
            masked_views: vec!["head".into()],
            mask_class: 0,
            chunk_len: 10,
            keep_idle: true,
            ..DatasetOptions::default()
        },
    )
    .unwrap();
    assert!(data.skipped().is_empty());
    assert_eq!(data.dims(), (29, 14));
    let idle = (0..data.len())
        .filter(|&i| data.is_idle(i) == Some(true))
        .count();
    // The idle segment: the ticks before the click (give or take the first frame's wait).
    assert!(
        idle as u64 + 2 >= r.idle_ticks && idle as u64 <= r.idle_ticks,
        "{idle} idle samples, {} idle ticks",
        r.idle_ticks
    );
    let first = data.get(0).unwrap();
    assert_eq!(first.images.len(), 3);
    assert_eq!((first.images[0].width, first.images[0].height), (32, 24));
    assert!(
        first.masks[0].data.iter().all(|&v| v == 0),
        "no mask before the click"
    );
    let last = data.get(data.len() - 1).unwrap();
    assert!(!last.idle);
    // After the click the head mask marks the target (unless it is in the bin out of view).
    let mid = data.get(r.idle_ticks as usize + 5).unwrap();
    assert!(mid.masks[0].data.contains(&1));
}

#[test]
fn perturbed_demonstrations_leave_the_plan_and_record_it() {
    let cfg = config();
    let dir = tempfile::tempdir().unwrap();
    let cc = CollectConfig {
        condition: basic(),
        episodes: 4,
        seed: 0,
        resolution: (32, 24),
        frame_every: 1,
        time_limit_s: 40.0,
        dir: dir.path().join("episodes"),
        fixed_scene: Some(0),
        perturb: vca_sim_scene::perturb::PerturbConfig {
            joint_rad: 0.01,
            gripper: 0.1,
        },
        reset_fraction: 0.0,
    };
    let recorded = collect::collect(&cfg, &cc, &mut |_| {}).unwrap();
    // The expert still does the task from the perturbed states.
    for r in &recorded {
        assert_eq!(r.outcome, Outcome::Success, "{r:?}");
    }
    let data = Dataset::open(
        &cc.dir,
        DatasetOptions {
            cameras: vec!["head".into()],
            masked_views: vec!["head".into()],
            mask_class: 0,
            chunk_len: 5,
            keep_idle: true,
            ..DatasetOptions::default()
        },
    )
    .unwrap();
    let first_of = |e: u32| {
        (0..data.len())
            .find(|&i| data.get(i).unwrap().episode == e)
            .unwrap()
    };
    // Episodes 2 and 3 wait 75 and 100 ticks: longer than the expert's chunks (50 ticks) and
    // at the same phase of its 5-tick chunk cadence, so at any tick since the click the executor
    // ensembles the same chunks in both and the executed plan (the label) is the same tick for
    // tick. (A click at another phase, or after fewer holding chunks, blends the first planned
    // chunks differently: rt-core's ensembling is part of what is recorded.)
    let (e1, e2) = (first_of(2), first_of(3));
    let (idle1, idle2) = (
        recorded[2].idle_ticks as usize,
        recorded[3].idle_ticks as usize,
    );
    assert!(
        idle1 >= 50 && idle2 >= 50 && idle1 % 5 == idle2 % 5,
        "{idle1} {idle2}"
    );
    // Before the click the plan holds the arms at home: the same labels, while the measured
    // arms were pushed differently.
    let (a, b) = (data.get(e1 + 40).unwrap(), data.get(e2 + 40).unwrap());
    assert!(a.idle && b.idle);
    assert_eq!(a.actions, b.actions);
    let moved = a
        .proprio
        .iter()
        .zip(&b.proprio)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(moved > 1e-3, "proprio differs by {moved}");
    // After the click both label the same plan (the expert plans from its own unperturbed
    // command, home, not from where the arms were pushed), tick for tick since the click.
    for k in [10, 100, 300] {
        let (a, b) = (
            data.get(e1 + idle1 + k).unwrap(),
            data.get(e2 + idle2 + k).unwrap(),
        );
        assert!(!a.idle && !b.idle);
        assert_ne!(a.proprio, b.proprio, "{k} ticks after the click");
        let most = a
            .actions
            .iter()
            .zip(&b.actions)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        if k < 130 {
            // Before the grasp (about 135 ticks after the click): the same plan, exactly.
            assert_eq!(most, 0.0, "{k} ticks after the click");
        } else {
            // After it the expert replans the rest from the block's real pose in the hand,
            // which the offsets moved by a fraction of a millimetre.
            assert!(most < 1e-3, "{k} ticks after the click: {most}");
        }
    }
}

/// Reaches toward a fixed pose off home (shoulder pans +0.3 rad) after the click and ignores
/// resets: what a policy that never learned the reset does.
#[derive(Debug, Default)]
struct Stubborn {
    start: Option<Vec<f32>>,
}

impl ChunkSource for Stubborn {
    fn model_id(&self) -> String {
        "stubborn".into()
    }
    fn takes_target(&self) -> bool {
        true
    }
    fn views(&self) -> Vec<View> {
        Vec::new()
    }
    fn chunk_len(&self) -> usize {
        10
    }
    fn on_prompt(&mut self, obs: &Observation<'_>, _: u16) -> Result<(), SourceError> {
        let mut pose: Vec<f32> = obs.measured.iter().map(|&v| v as f32).collect();
        pose[0] += 0.3;
        pose[7] += 0.3;
        self.start = Some(pose);
        Ok(())
    }
    fn on_reset(&mut self, _: &Observation<'_>) {}
    fn update(&mut self, _: &Observation<'_>) {}
    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError> {
        let row = match &self.start {
            Some(p) => p.clone(),
            None => obs.measured.iter().map(|&v| v as f32).collect(),
        };
        Ok(row.repeat(10))
    }
    fn is_idle(&self) -> Option<bool> {
        None
    }
}

#[test]
fn the_reset_probe_judges_the_return_home_and_reset_episodes_record_it() {
    let cfg = config();
    let reset = Condition::parse_list(TaskKind::BlockSorting, "basic+reset").unwrap();
    assert_eq!(reset[0].probe, Probe::Reset);
    assert_eq!(reset[0].name(), "block-sorting/basic+reset");
    let e = Condition::parse_list(TaskKind::BlockSorting, "basic+resets").unwrap_err();
    assert!(e.to_string().contains("+reset"), "{e}");
    let plan = EvalPlan {
        conditions: reset,
        trials: 3,
        seed: 1_000_000,
        trial: TrialConfig::default(),
    };
    // The expert interrupts its reach, returns home and takes nothing.
    let rows = harness::evaluate(&cfg, &plan, &label("expert"), None, &mut |_, r| {
        let delay = harness::reset_delay_s(r.seed);
        assert!(harness::RESET_DELAY_S.contains(&delay));
        assert!(
            r.sim_s < delay + harness::RESET_SETTLE_S + 0.5,
            "{}",
            r.sim_s
        );
        assert_eq!(r.first_grasped, None, "seed {}", r.seed);
    })
    .unwrap();
    assert_eq!(rows[0].success, 3, "{:?}", rows[0].trial_results);
    // A policy that keeps reaching is not home.
    let stubborn: Box<dyn ChunkSource> = Box::<Stubborn>::default();
    let mut rows2 = harness::evaluate(&cfg, &plan, &label("VCA"), Some(stubborn), &mut |_, r| {
        assert!(r.ran_to_limit);
    })
    .unwrap();
    assert_eq!(rows2[0].not_home, 3, "{:?}", rows2[0].trial_results);
    assert_eq!(rows2[0].success, 0);
    let mut all = rows;
    all.append(&mut rows2);
    let report = Report { rows: all };
    let table = report.table();
    assert_eq!(cells(&table, "Not home"), ["0", "3"], "{table}");
    assert_eq!(cells(&table, "Taken"), ["0", "0"], "{table}");
    assert!(table.contains("basic+reset"), "{table}");
    check_files(&report);

    // A reset episode: the click, the reset mid-reach (the mask empty from then on), the
    // return home and the wait there, all recorded.
    let dir = tempfile::tempdir().unwrap();
    let cc = CollectConfig {
        condition: basic(),
        episodes: 1,
        seed: 7,
        resolution: (32, 24),
        frame_every: 1,
        time_limit_s: 40.0,
        dir: dir.path().join("episodes"),
        fixed_scene: None,
        perturb: Default::default(),
        reset_fraction: 1.0,
    };
    let r = collect::collect(&cfg, &cc, &mut |_| {}).unwrap().remove(0);
    let after = r.reset_after_ticks.expect("a reset episode");
    assert_eq!(Some(after), collect::reset_tick(&cc, 0));
    assert!((25..=125).contains(&after), "{after}");
    assert_eq!(r.outcome, Outcome::Success, "home and nothing taken");
    let data = Dataset::open(
        &cc.dir,
        DatasetOptions {
            cameras: vec!["head".into()],
            masked_views: vec!["head".into()],
            mask_class: 0,
            chunk_len: 10,
            keep_idle: true,
            ..DatasetOptions::default()
        },
    )
    .unwrap();
    let reset_at = (r.idle_ticks + after) as usize;
    let before = data.get(reset_at - 5).unwrap();
    assert!(before.masks[0].data.contains(&1), "the target's mask");
    let home = data.get(0).unwrap().actions[..14].to_vec();
    let reach = |i: usize| {
        let s = data.get(i).unwrap();
        (0..14)
            .map(|j| (s.actions[j] - home[j]).abs())
            .fold(0.0f32, f32::max)
    };
    assert!(reach(reset_at) > 0.02, "moving at the reset");
    for i in reset_at + 2..data.len() {
        assert!(
            data.get(i).unwrap().masks[0].data.iter().all(|&v| v == 0),
            "sample {i}: the mask is empty after the reset"
        );
    }
    // The last second: at home, waiting.
    let n = data.len();
    assert!(n > reset_at + collect::RESET_WAIT_TICKS as usize);
    for i in n - collect::RESET_WAIT_TICKS as usize..n {
        assert!(reach(i) < 0.01, "sample {i} is {} rad from home", reach(i));
    }
}

/// A policy without target that sorts some other block: the scripted expert, given the first
/// other block on the table instead of the clicked one.
#[derive(Debug, Default)]
struct OtherBlock {
    expert: Option<vca_sim_scene::expert::Expert>,
}

impl ChunkSource for OtherBlock {
    fn model_id(&self) -> String {
        "other-block".into()
    }
    fn takes_target(&self) -> bool {
        false
    }
    fn views(&self) -> Vec<View> {
        Vec::new()
    }
    fn chunk_len(&self) -> usize {
        vca_sim_scene::expert::ExpertConfig::default().chunk_len
    }
    fn on_prompt(&mut self, obs: &Observation<'_>, target: u16) -> Result<(), SourceError> {
        use vca_sim_scene::expert::{Expert, ExpertConfig};
        let other = obs
            .scene
            .objects
            .iter()
            .map(|o| o.id)
            .find(|&id| id != target && Expert::check_target(obs.scene, id).is_ok())
            .expect("another block on the table");
        let mut e = Expert::new(ExpertConfig::default(), TaskKind::BlockSorting, obs.scene);
        e.on_prompt(obs.scene, other, obs.tick, obs.measured)?;
        self.expert = Some(e);
        Ok(())
    }
    fn on_reset(&mut self, _: &Observation<'_>) {}
    fn update(&mut self, obs: &Observation<'_>) {
        if let Some(e) = &mut self.expert {
            e.update(obs.scene, obs.tick, obs.measured);
        }
    }
    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError> {
        Ok(match &self.expert {
            Some(e) => e.chunk(obs.tick),
            None => (0..self.chunk_len())
                .flat_map(|_| obs.measured.iter().map(|&q| q as f32))
                .collect(),
        })
    }
    fn is_idle(&self) -> Option<bool> {
        None
    }
    fn handover(&self, t_obs: u64) -> bool {
        self.expert.as_ref().is_some_and(|e| e.handover(t_obs))
    }
}

/// Vanilla ACT is judged both ways (issue 18's table): the paper's untargeted success (some
/// block sorted) and the targeted judge against the clicked block, whose wrong target is what
/// the mask buys. A policy that sorts another block than the clicked one succeeds untargeted
/// and is a wrong target under the targeted judge, in the counts, the table and the files.
#[test]
fn a_policy_without_target_is_judged_both_ways() {
    let cfg = config();
    let args = EvalArgs {
        config: "config/sim.toml".into(),
        task: "block-sorting".into(),
        condition: "basic,basic+reset".into(),
        trials: 2,
        seed: 1_000_000,
        time_limit_s: 45.0,
        idle_s: 0.2,
        query_every: 5,
        latency_ms: 0.0,
        aggregator: None,
        json: None,
        csv: None,
        quiet: true,
    };
    let plan = args.plan().unwrap();
    let source: Box<dyn ChunkSource> = Box::<OtherBlock>::default();
    let rows = harness::evaluate(&cfg, &plan, &label("ACT"), Some(source), &mut |c, r| {
        if c.probe == Probe::Task {
            assert_eq!(r.outcome, Outcome::Success, "some block sorted: {r:?}");
            assert_eq!(r.targeted_outcome, Some(Outcome::WrongTarget), "{r:?}");
            assert_ne!(r.first_grasped, Some(r.target));
        } else {
            assert_eq!(r.targeted_outcome, None, "a reset probe has one judge");
        }
    })
    .unwrap();
    let report = Report { rows };
    let (task, reset) = (&report.rows[0], &report.rows[1]);
    assert_eq!((task.success, task.wrong_target), (2, None));
    assert_eq!(
        (task.targeted_success, task.targeted_wrong_target),
        (Some(0), Some(2))
    );
    assert_eq!(
        (reset.targeted_success, reset.targeted_wrong_target),
        (None, None)
    );
    let table = report.table();
    assert_eq!(cells(&table, "Success rate (%)")[0], "100", "{table}");
    assert_eq!(
        cells(&table, "Targeted judge: success (%)"),
        ["0", "-"],
        "{table}"
    );
    assert_eq!(
        cells(&table, "Targeted judge: wrong target"),
        ["2", "-"],
        "{table}"
    );
    let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(json["rows"][0]["targeted_wrong_target"], 2);
    assert_eq!(
        json["rows"][0]["trial_results"][0]["targeted_outcome"],
        "wrong target"
    );
    let csv = report.to_csv();
    let line: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(&line[line.len() - 2..], ["0", "2"], "{csv}");
    check_files(&report);
}
