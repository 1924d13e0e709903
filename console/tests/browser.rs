//! vca-console in a real browser (Debian's Chromium driven by playwright-core): every operator
//! action is checked on the bus, where rt-core and the ml-worker would see it. Screenshots go to
//! `$CARGO_TARGET_DIR/test-artifacts/console/`.
//!
//! Skipped with a message when node, Chromium or the harness's node_modules are missing, unless
//! `CI` is set (then that is a failure).

mod common;

use std::time::Duration;

use common::*;
use vca_protocol::msg::{
    CommandKind, EStopSource, EpisodeOutcome, FailureCategory, Header, OperatorCommand, Prompt,
    PromptKind, RtState, RtStatus, Time, WorkerHealth,
};

const WAIT: Duration = Duration::from_secs(5);

fn stamp_of(v: &serde_json::Value) -> Time {
    Time {
        sec: v["sec"].as_i64().expect("sec") as i32,
        nanosec: v["nanosec"].as_u64().expect("nanosec") as u32,
    }
}

fn ensure(cond: bool, what: impl FnOnce() -> String) -> Result<(), String> {
    if cond { Ok(()) } else { Err(what()) }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-2
}

/// The prompt is for the frame the page showed: a published stamp, between the frames shown
/// just before and just after the click.
fn check_stamp(p: &Prompt, step: &Step, published: &[Time]) -> Result<(), String> {
    let s = p.header.stamp;
    ensure(published.contains(&s), || {
        format!("prompt stamp {s:?} is no published frame's")
    })?;
    let (before, after) = (
        stamp_of(&step.data["before"]),
        stamp_of(&step.data["after"]),
    );
    ensure(
        before.as_nanos() <= s.as_nanos() && s.as_nanos() <= after.as_nanos(),
        || format!("prompt stamp {s:?} not between the shown frames {before:?} and {after:?}"),
    )?;
    ensure(p.header.frame_id == "head", || {
        format!("prompt frame_id {:?}", p.header.frame_id)
    })
}

fn expect_prompt(rig: &Rig) -> Result<Prompt, String> {
    rig.next_prompt(WAIT)
        .ok_or_else(|| "no Prompt on the bus".to_owned())
}

fn expect_command(rig: &Rig, beats: &mut u64) -> Result<OperatorCommand, String> {
    let c = rig
        .next_command(WAIT, beats)
        .ok_or_else(|| "no OperatorCommand on the bus".to_owned())?;
    ensure(c.operator_id == "vca-console", || {
        format!("operator_id {:?}", c.operator_id)
    })?;
    Ok(c)
}

fn point_at(step: &Step, cx: &str, cy: &str) -> (f64, f64) {
    let rect = Rect::of(&step.data["rect"]);
    rect.to_frame(
        step.data[cx].as_f64().unwrap(),
        step.data[cy].as_f64().unwrap(),
    )
}

type Rgba = [u8; 4];

fn pixel(img: &(u32, u32, Vec<u8>), x: f64, y: f64) -> Rgba {
    let (w, _, px) = img;
    let i = ((y.round() as u32 * w + x.round() as u32) * 4) as usize;
    [px[i], px[i + 1], px[i + 2], px[i + 3]]
}

/// Compares the screenshots before and after masks at frame points (see the scene in
/// tests/common): class 1 (red) over the first block, class 2 (blue) over the second, nothing
/// elsewhere.
fn check_masks(step: &Step) -> Result<(), String> {
    let rect = Rect::of(&step.data["rect"]);
    let dpr = step.data["dpr"].as_f64().unwrap_or(1.0);
    let before = read_png(std::path::Path::new(step.data["before"].as_str().unwrap()));
    let after = read_png(std::path::Path::new(step.data["after"].as_str().unwrap()));
    let at = |img: &(u32, u32, Vec<u8>), fx: f64, fy: f64| {
        let (cx, cy) = rect.to_client(fx, fy);
        pixel(img, cx * dpr, cy * dpr)
    };
    let (b0, a0) = (at(&before, 160.0, 140.0), at(&after, 160.0, 140.0));
    ensure(
        a0[0] + 3 >= b0[0] && a0[1] + 20 < b0[1] && a0[2] + 20 < b0[2],
        || format!("class 1 (red) overlay missing at frame (160, 140): {b0:?} -> {a0:?}"),
    )?;
    let (b1, a1) = (at(&before, 440.0, 320.0), at(&after, 440.0, 320.0));
    ensure(a1[2] > b1[2] + 20 && a1[0] + 20 < b1[0], || {
        format!("class 2 (blue) overlay missing at frame (440, 320): {b1:?} -> {a1:?}")
    })?;
    for (fx, fy) in [(600.0, 420.0), (295.0, 335.0), (60.0, 300.0)] {
        let (b, a) = (at(&before, fx, fy), at(&after, fx, fy));
        ensure((0..3).all(|c| a[c].abs_diff(b[c]) <= 8), || {
            format!("frame ({fx}, {fy}) has no mask but changed: {b:?} -> {a:?}")
        })?;
    }
    Ok(())
}

#[test]
fn operator_actions_in_a_real_browser_reach_the_bus() {
    if !browser_available("operator_actions_in_a_real_browser_reach_the_bus") {
        return;
    }
    let mut rig = Rig::start(&[]);
    let mut camera = Camera::start(&rig.bus, 15.0);
    let masks = rig
        .bus
        .publisher(vca_bus::topics::masks(rig.bus.keys()))
        .unwrap();
    let status_pub = rig
        .bus
        .publisher(vca_bus::topics::status(rig.bus.keys()))
        .unwrap();
    let health_pub = rig
        .bus
        .publisher(vca_bus::topics::worker_health(rig.bus.keys()))
        .unwrap();
    let mut script = Script::start("console.spec.mjs", &rig.url, &[], Duration::from_secs(90));
    let expected = [
        "frame",
        "click",
        "shift-click",
        "drag",
        "reset-key",
        "reset-button",
        "estop-key",
        "estop-button",
        "commands",
        "heartbeat",
        "publish-masks",
        "masks",
        "publish-status",
        "status-shown",
        "stop-camera",
        "stale",
        "closed",
    ];
    let mut seen = Vec::new();
    let mut failures = Vec::new();
    let mut beats = 0u64;
    let mut first_point = (0.0, 0.0);
    let mut last_seq = 0u64;
    while let Some(step) = script.next_step() {
        let published = camera.stamps();
        let result: Result<(), String> = match step.name.as_str() {
            "frame" => {
                let s = &step.data["shown"];
                ensure(
                    s["width"] == W && s["height"] == H && s["camera"] == "head",
                    || format!("shown frame {s}"),
                )
                .and_then(|()| {
                    ensure(published.contains(&stamp_of(s)), || {
                        format!("shown stamp {s} was never published")
                    })
                })
            }
            "click" => expect_prompt(&rig).and_then(|p| {
                let (x, y) = point_at(&step, "cx", "cy");
                first_point = (x, y);
                last_seq = p.seq;
                check_stamp(&p, &step, &published)?;
                ensure(
                    p.kind == PromptKind::Points
                        && p.class_id == 0
                        && p.points.len() == 1
                        && p.points[0].positive,
                    || format!("click gave {p:?}"),
                )?;
                ensure(
                    close(f64::from(p.points[0].x), x) && close(f64::from(p.points[0].y), y),
                    || format!("click at frame ({x}, {y}) arrived as {:?}", p.points[0]),
                )
            }),
            "shift-click" => expect_prompt(&rig).and_then(|p| {
                let (x, y) = point_at(&step, "cx", "cy");
                check_stamp(&p, &step, &published)?;
                ensure(p.seq > last_seq, || {
                    format!("seq {} after {last_seq}", p.seq)
                })?;
                last_seq = p.seq;
                ensure(
                    p.kind == PromptKind::Points && p.class_id == 0 && p.points.len() == 2,
                    || format!("shift-click gave {p:?}"),
                )?;
                let (q0, q1) = (p.points[0], p.points[1]);
                ensure(
                    q0.positive
                        && close(f64::from(q0.x), first_point.0)
                        && close(f64::from(q0.y), first_point.1),
                    || format!("first point not kept: {q0:?}"),
                )?;
                ensure(
                    !q1.positive && close(f64::from(q1.x), x) && close(f64::from(q1.y), y),
                    || format!("shift-click at frame ({x}, {y}) after resize arrived as {q1:?}"),
                )
            }),
            "drag" => expect_prompt(&rig).and_then(|p| {
                let rect = Rect::of(&step.data["rect"]);
                let a = &step.data["a"];
                let b = &step.data["b"];
                let (ax, ay) = rect.to_frame(a[0].as_f64().unwrap(), a[1].as_f64().unwrap());
                let (bx, by) = rect.to_frame(b[0].as_f64().unwrap(), b[1].as_f64().unwrap());
                let want = [ax.min(bx), ay.min(by), ax.max(bx), ay.max(by)];
                ensure(
                    p.kind == PromptKind::Box && p.class_id == 2 && p.points.is_empty(),
                    || format!("drag gave {p:?}"),
                )?;
                ensure(
                    (0..4).all(|i| close(f64::from(p.box_xyxy[i]), want[i])),
                    || format!("box {:?}, expected {want:?}", p.box_xyxy),
                )
            }),
            "reset-key" | "reset-button" => expect_prompt(&rig).and_then(|p| {
                let class = if step.name == "reset-key" { 2 } else { 0 };
                ensure(
                    p.kind == PromptKind::Reset && p.class_id == class && p.points.is_empty(),
                    || format!("{} gave {p:?}", step.name),
                )
            }),
            "estop-key" | "estop-button" => expect_command(&rig, &mut beats).and_then(|c| {
                ensure(c.command == CommandKind::EStop, || {
                    format!("{} gave {c:?}", step.name)
                })
            }),
            "commands" => (|| {
                let want = [
                    CommandKind::Enable,
                    CommandKind::Home,
                    CommandKind::ClearFault,
                    CommandKind::Disable,
                    CommandKind::StartEpisode,
                    CommandKind::StopEpisode,
                    CommandKind::DiscardEpisode,
                    CommandKind::HandoverBegin,
                    CommandKind::HandoverEnd,
                    CommandKind::HandoverBegin,
                    CommandKind::HandoverEnd,
                    CommandKind::SelectClass,
                ];
                for kind in want {
                    let c = expect_command(&rig, &mut beats)?;
                    ensure(c.command == kind, || {
                        format!("expected {kind:?}, got {c:?}")
                    })?;
                    match kind {
                        CommandKind::StartEpisode => {
                            ensure(c.task_name == "pick the red block", || {
                                format!("task name {:?}", c.task_name)
                            })?
                        }
                        CommandKind::StopEpisode => ensure(
                            c.outcome == EpisodeOutcome::Failure
                                && c.failure_category == FailureCategory::Handover,
                            || format!("stop gave {c:?}"),
                        )?,
                        CommandKind::SelectClass => {
                            ensure(c.class_id == 1, || format!("select gave {c:?}"))?
                        }
                        _ => {}
                    }
                }
                Ok(())
            })(),
            "heartbeat" => {
                let (b, others) = rig.count_commands(Duration::from_millis(700));
                beats += b;
                ensure(others.is_empty() && b > 0 && beats > 0, || {
                    format!("{b} heartbeats in 700 ms (total {beats}), other commands {others:?}")
                })
            }
            "publish-masks" => {
                let newest = *published.last().expect("frames were published");
                let m = rect_masks(
                    newest,
                    &[(0, 100, 80, 220, 200, 0.91), (1, 380, 260, 500, 380, 0.77)],
                    4,
                );
                for _ in 0..3 {
                    masks.put_blocking(&m).unwrap();
                    std::thread::sleep(Duration::from_millis(50));
                }
                Ok(())
            }
            "masks" => check_masks(&step),
            "publish-status" => {
                let status = RtStatus {
                    header: Header::new(Time::now(), "robot"),
                    state: RtState::EStop,
                    estop_source: EStopSource::Operator,
                    estop_reason: "operator e-stop".into(),
                    chunk_latency_ticks: 7,
                    starvation_events: 3,
                    ..RtStatus::default()
                };
                let health = WorkerHealth {
                    header: Header::new(Time::now(), "worker"),
                    device: "cpu".into(),
                    fallback: "ground-truth-masks".into(),
                    selected_class: 0,
                    queued_classes: vec![2, 1],
                    ..WorkerHealth::default()
                };
                for _ in 0..3 {
                    status_pub.put_blocking(&status).unwrap();
                    health_pub.put_blocking(&health).unwrap();
                    std::thread::sleep(Duration::from_millis(50));
                }
                Ok(())
            }
            "status-shown" => {
                let text = |k: &str| step.data[k].as_str().unwrap_or("").to_owned();
                ensure(text("badge") == "rt-core: e-stop", || {
                    format!("badge {:?}", text("badge"))
                })
                .and_then(|()| {
                    ensure(
                        text("rt").contains("operator: operator e-stop")
                            && text("rt").contains("7 ticks"),
                        || format!("rt-core panel {:?}", text("rt")),
                    )
                })
                .and_then(|()| {
                    ensure(
                        text("worker").contains("ground-truth-masks")
                            && text("worker").contains("cpu")
                            // The target queue, 1-based as the class buttons.
                            && text("worker").contains("next: 3, 2"),
                        || format!("ml-worker panel {:?}", text("worker")),
                    )
                })
            }
            "stop-camera" => {
                camera.stop();
                Ok(())
            }
            "stale" => ensure(
                step.data["banners"].as_array().is_some_and(|b| {
                    b.iter().any(|s| {
                        let s = s.as_str().unwrap_or("");
                        s.starts_with("stale:") && s.contains("camera/head")
                    })
                }),
                || format!("banners {}", step.data["banners"]),
            ),
            "closed" => {
                // The page is gone: its presence runs out and the heartbeat must stop.
                std::thread::sleep(Duration::from_millis(1200));
                let _ = rig.count_commands(Duration::from_millis(10));
                let (b, _) = rig.count_commands(Duration::from_millis(1000));
                ensure(b == 0, || format!("{b} heartbeats after the page closed"))
            }
            other => Err(format!("unexpected step {other}")),
        };
        if let Err(e) = &result {
            failures.push(format!("{}: {e}", step.name));
        }
        script.answer(&result);
        seen.push(step.name);
    }
    let script_ok = script.finish();
    assert!(failures.is_empty(), "failed steps: {failures:#?}");
    assert!(
        script_ok,
        "the browser script failed (see its output above)"
    );
    assert_eq!(seen, expected, "steps seen");
    assert!(
        rig.stop_console(),
        "vca-console did not exit cleanly on SIGTERM"
    );
}

#[test]
fn a_console_that_requires_its_token_refuses_control_without_it() {
    if !browser_available("a_console_that_requires_its_token_refuses_control_without_it") {
        return;
    }
    let mut rig = Rig::start(&["--require-token"]);
    let token = rig.token.clone().expect("the token is printed at start");
    assert_eq!(token.len(), 64);
    let _camera = Camera::start(&rig.bus, 10.0);
    let mut script = Script::start(
        "token.spec.mjs",
        &rig.url,
        &[("VCA_TOKEN", &token)],
        Duration::from_secs(60),
    );
    let mut seen = Vec::new();
    let mut failures = Vec::new();
    while let Some(step) = script.next_step() {
        let result = match step.name.as_str() {
            "refused" => (|| {
                ensure(
                    rig.next_prompt(Duration::from_millis(300)).is_none(),
                    || "a prompt without the token reached the bus".into(),
                )?;
                let (beats, others) = rig.count_commands(Duration::from_millis(300));
                ensure(beats == 0 && others.is_empty(), || {
                    format!("without the token: {beats} heartbeats, commands {others:?}")
                })?;
                let unauthorised = step.data["stats"]["unauthorised"].as_u64().unwrap_or(0);
                ensure(unauthorised >= 2, || {
                    format!("unauthorised counter {unauthorised}")
                })?;
                ensure(
                    step.data["refusals"].as_array().is_some_and(|r| {
                        r.iter().any(|x| {
                            x["reason"]
                                .as_str()
                                .unwrap_or("")
                                .contains("not authorised")
                        })
                    }),
                    || format!("refusals {}", step.data["refusals"]),
                )
            })(),
            "wrong-token" => ensure(step.data["status"] == 403, || {
                format!("a wrong token got HTTP {}", step.data["status"])
            }),
            "authorised" => rig
                .next_prompt(WAIT)
                .ok_or_else(|| "no prompt with the token".to_owned())
                .and_then(|p| ensure(p.kind == PromptKind::Points, || format!("{p:?}"))),
            "shutdown" => ensure(rig.stop_console(), || {
                "vca-console did not exit cleanly on SIGTERM with a page open".into()
            }),
            "disconnected" => Ok(()),
            other => Err(format!("unexpected step {other}")),
        };
        if let Err(e) = &result {
            failures.push(format!("{}: {e}", step.name));
        }
        script.answer(&result);
        seen.push(step.name);
    }
    let script_ok = script.finish();
    assert!(failures.is_empty(), "failed steps: {failures:#?}");
    assert!(
        script_ok,
        "the browser script failed (see its output above)"
    );
    assert_eq!(
        seen,
        [
            "refused",
            "wrong-token",
            "authorised",
            "shutdown",
            "disconnected"
        ]
    );
}
