//! The bus side: tasks that fill the [`Hub`] from the robot's topics, and [`Control`], which
//! publishes what the operator does (prompts, commands, the presence heartbeat).

use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;
use tokio::sync::watch;
use tokio::task::JoinHandle;
use vca_bus::{Bus, BusError, Publisher, topics};
use vca_protocol::msg::{OperatorCommand, Prompt, Time};

use crate::frame;
use crate::hub::{Component, Hub};
use crate::wire::{self, FromPage, Refusal};

/// How often the presence heartbeat goes out while the operator is at a page (rt-core's default
/// watchdog is 1000 ms; the launcher's own heartbeat uses the same period).
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(200);
/// A page's presence counts for this long (a page sends it every 200 ms while visible).
pub const PRESENCE_TIMEOUT: Duration = Duration::from_millis(600);

/// Starts one task per topic the console shows. They end when `shutdown` turns true or the bus
/// closes.
pub fn spawn_listeners(
    bus: &Bus,
    hub: Arc<Hub>,
    jpeg_quality: u8,
    shutdown: watch::Receiver<bool>,
) -> Result<Vec<JoinHandle<()>>, BusError> {
    let k = bus.keys().clone();
    let mut tasks = Vec::new();
    for (i, name) in hub.cameras().to_vec().into_iter().enumerate() {
        let sub = bus.camera_subscriber(&name)?;
        let (hub, mut stop) = (hub.clone(), shutdown.clone());
        tasks.push(tokio::spawn(async move {
            loop {
                let r = tokio::select! {
                    r = sub.next() => r,
                    _ = stop.changed() => return,
                };
                let frame = match r {
                    Ok(r) => r.msg,
                    Err(BusError::Closed) => return,
                    Err(e) => {
                        tracing::debug!(%e, camera = name, "frame rejected");
                        continue;
                    }
                };
                hub.heard(Component::Camera(i));
                if !hub.camera_watched(i) {
                    continue;
                }
                let cam = name.clone();
                let encoded =
                    tokio::task::spawn_blocking(move || frame::encode(&cam, &frame, jpeg_quality))
                        .await;
                match encoded {
                    Ok(Ok(f)) => hub.set_frame(i, f),
                    Ok(Err(e)) => tracing::warn!(%e, camera = name, "frame not shown"),
                    Err(e) => tracing::error!(%e, "frame encoder task failed"),
                }
            }
        }));
    }
    tasks.push(forward(
        bus.subscriber(topics::masks(&k))?,
        hub.clone(),
        shutdown.clone(),
        Component::Masks,
        "masks",
        |h, json| h.set_masks(json),
    ));
    tasks.push(forward(
        bus.subscriber(topics::status(&k))?,
        hub.clone(),
        shutdown.clone(),
        Component::RtCore,
        "status",
        |h, json| h.set_status(json),
    ));
    tasks.push(forward(
        bus.subscriber(topics::worker_health(&k))?,
        hub,
        shutdown,
        Component::MlWorker,
        "health",
        |h, json| h.set_health(json),
    ));
    Ok(tasks)
}

/// `{"t": tag, "msg": <the message as JSON>}`: the protocol types' own serde form (enums as
/// their wire numbers, stamps as `{sec, nanosec}`).
pub fn page_json<M: Serialize>(tag: &str, msg: &M) -> Arc<str> {
    #[derive(Serialize)]
    struct Tagged<'a, M> {
        t: &'a str,
        msg: &'a M,
    }
    serde_json::to_string(&Tagged { t: tag, msg })
        .expect("protocol messages serialise")
        .into()
}

fn forward<M: vca_protocol::Message>(
    sub: vca_bus::Subscriber<M>,
    hub: Arc<Hub>,
    mut stop: watch::Receiver<bool>,
    component: Component,
    tag: &'static str,
    set: fn(&Hub, Arc<str>),
) -> JoinHandle<()> {
    tokio::spawn(async move {
        loop {
            let r = tokio::select! {
                r = sub.next() => r,
                _ = stop.changed() => return,
            };
            match r {
                Ok(r) => {
                    hub.heard(component);
                    set(&hub, page_json(tag, &r.msg));
                }
                Err(BusError::Closed) => return,
                Err(e) => tracing::debug!(%e, tag, "message rejected"),
            }
        }
    })
}

/// Counters the console reports (`/api/stats` and every page).
#[derive(Debug, Default, Serialize)]
pub struct Counters {
    /// Control messages refused for a missing or wrong token.
    pub unauthorised: AtomicU64,
    /// Page messages refused for other reasons (malformed, out of the frame, ...).
    pub invalid: AtomicU64,
    /// Prompts published.
    pub prompts: AtomicU64,
    /// Commands published (heartbeats not included).
    pub commands: AtomicU64,
    /// Heartbeats published.
    pub heartbeats: AtomicU64,
}

/// Publishes the operator's prompts and commands, numbering them, and keeps the presence
/// heartbeat going while a page says the operator is there.
#[derive(Debug)]
pub struct Control {
    prompts: Publisher<Prompt>,
    commands: Publisher<OperatorCommand>,
    operator_id: String,
    classes: u8,
    prompt_seq: AtomicU64,
    command_seq: AtomicU64,
    last_presence: Mutex<Option<Instant>>,
    /// What was refused and sent.
    pub counters: Counters,
}

impl Control {
    /// Declares the publishers. `classes` bounds class ids (1..=16).
    pub fn new(bus: &Bus, operator_id: &str, classes: u8) -> Result<Control, BusError> {
        let k = bus.keys();
        Ok(Control {
            prompts: bus.publisher(topics::prompt(k))?,
            commands: bus.publisher(topics::command(k))?,
            operator_id: operator_id.to_owned(),
            classes,
            prompt_seq: AtomicU64::new(0),
            command_seq: AtomicU64::new(0),
            last_presence: Mutex::new(None),
            counters: Counters::default(),
        })
    }

    /// Configured class count.
    pub fn classes(&self) -> u8 {
        self.classes
    }

    /// Acts on a control message from a page; `frame_size` is the size of the newest frame of
    /// the prompt's camera. Returns what to acknowledge (`prompt 3`, `command estop 7`).
    pub async fn apply(
        &self,
        msg: &FromPage,
        frame_size: impl Fn(&str) -> Option<(u32, u32)>,
    ) -> Result<Option<String>, Refusal> {
        match msg {
            FromPage::Presence => {
                *self.last_presence.lock().expect("presence lock") = Some(Instant::now());
                Ok(None)
            }
            FromPage::View { .. } => Ok(None),
            FromPage::Prompt(p) => {
                let mut prompt = wire::to_prompt(p, frame_size(&p.camera), self.classes, 0)?;
                // Numbered once accepted: refused prompts leave no gap.
                let seq = self.prompt_seq.fetch_add(1, Ordering::Relaxed) + 1;
                prompt.seq = seq;
                self.prompts
                    .put(&prompt)
                    .await
                    .map_err(|e| Refusal::Bus(e.to_string()))?;
                self.counters.prompts.fetch_add(1, Ordering::Relaxed);
                tracing::info!(seq, class = p.class_id, kind = ?prompt.kind, "prompt");
                Ok(Some(format!("prompt {seq}")))
            }
            FromPage::Command(c) => {
                let mut cmd = wire::to_command(c, &self.operator_id, self.classes, 0, Time::now())?;
                let seq = self.command_seq.fetch_add(1, Ordering::Relaxed) + 1;
                cmd.seq = seq;
                self.commands
                    .put(&cmd)
                    .await
                    .map_err(|e| Refusal::Bus(e.to_string()))?;
                self.counters.commands.fetch_add(1, Ordering::Relaxed);
                tracing::info!(seq, command = ?cmd.command, "operator command");
                Ok(Some(format!("command {} {seq}", c.command)))
            }
        }
    }

    /// Whether a page reported the operator present within [`PRESENCE_TIMEOUT`].
    pub fn operator_present(&self) -> bool {
        self.last_presence
            .lock()
            .expect("presence lock")
            .is_some_and(|t| t.elapsed() <= PRESENCE_TIMEOUT)
    }

    /// Sends the heartbeat every [`HEARTBEAT_PERIOD`] while [`Control::operator_present`], until
    /// `shutdown`. When the console stops or every page closes, the heartbeat stops and rt-core's
    /// operator watchdog makes the arms hold.
    pub async fn run_heartbeat(self: Arc<Self>, mut shutdown: watch::Receiver<bool>) {
        let mut tick = tokio::time::interval(HEARTBEAT_PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = shutdown.changed() => return,
            }
            if !self.operator_present() {
                continue;
            }
            let seq = self.command_seq.fetch_add(1, Ordering::Relaxed) + 1;
            let beat = wire::heartbeat(&self.operator_id, seq, Time::now());
            match self.commands.put(&beat).await {
                Ok(()) => {
                    self.counters.heartbeats.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => tracing::warn!(%e, "operator heartbeat not sent"),
            }
        }
    }
}
