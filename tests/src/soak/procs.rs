//! The soak's child processes: started with their stdout read line by line on a thread (the
//! `ready` handshake, then events), stderr into a log file, killed on drop; and their resident
//! memory read from `/proc`.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// A running child process. Dropping it kills it (SIGKILL) and reaps it.
#[derive(Debug)]
pub struct Proc {
    /// Its role, for messages and the summary (`vca-rt`, `drives-left`, ...).
    pub name: String,
    child: Child,
    lines: Receiver<String>,
    log: PathBuf,
}

impl Proc {
    /// Starts `cmd` as `name`, its stderr into `log_dir/<name>.log` (appended: a restarted
    /// process keeps the log of the ones before); if `ready` is given, waits up to `timeout` for
    /// a stdout line equal to it.
    pub fn start(
        name: &str,
        mut cmd: Command,
        log_dir: &Path,
        ready: Option<&str>,
        timeout: Duration,
    ) -> Result<Proc> {
        let log = log_dir.join(format!("{name}.log"));
        let err = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .with_context(|| format!("opening {}", log.display()))?;
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::from(err))
            .stdin(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {name} ({cmd:?})"))?;
        let stdout = child.stdout.take().context("piped stdout")?;
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let p = Proc {
            name: name.to_owned(),
            child,
            lines,
            log,
        };
        if let Some(ready) = ready {
            let deadline = Instant::now() + timeout;
            loop {
                let left = deadline.saturating_duration_since(Instant::now());
                match p.lines.recv_timeout(left) {
                    Ok(l) if l == ready => break,
                    Ok(_) => continue,
                    Err(_) => bail!(
                        "{name} did not print {ready:?} within {timeout:?}; its log:\n{}",
                        p.log_tail(20)
                    ),
                }
            }
        }
        Ok(p)
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Stdout lines printed since the last call.
    pub fn new_lines(&self) -> Vec<String> {
        self.lines.try_iter().collect()
    }

    /// `Some(status)` once it has exited.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Resident set size now, KiB (`VmRSS` of `/proc/<pid>/status`).
    pub fn rss_kib(&self) -> Option<u64> {
        rss_kib(self.pid())
    }

    /// The last `n` lines of its stderr log.
    pub fn log_tail(&self, n: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `VmRSS` of process `pid`, KiB.
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Resident memory of one process role over the run, KiB: the first sample after the warm-up,
/// the last, and the largest.
#[derive(Debug, Clone, Copy, Default)]
pub struct RssTrack {
    /// First sample after the warm-up.
    pub start: Option<u64>,
    /// Latest sample.
    pub end: Option<u64>,
    /// Largest sample after the warm-up.
    pub max: u64,
}

impl RssTrack {
    /// Records a sample (KiB).
    pub fn sample(&mut self, kib: u64) {
        self.start.get_or_insert(kib);
        self.end = Some(kib);
        self.max = self.max.max(kib);
    }

    /// Growth from start to end, KiB (negative: shrank).
    pub fn growth(&self) -> i64 {
        match (self.start, self.end) {
            (Some(s), Some(e)) => e as i64 - s as i64,
            _ => 0,
        }
    }
}
