//! The child processes the launcher starts: the sibling binaries found next to `vca`, started
//! and waited for (a ready line on stdout or stderr) in one way, and stopped (SIGTERM, then
//! SIGKILL) when the launcher ends, however it ends.

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// A child process killed when the launcher ends, however it ends.
pub(crate) struct Process {
    /// What the logs call it.
    pub(crate) name: &'static str,
    /// The child.
    pub(crate) child: Child,
}

impl Drop for Process {
    fn drop(&mut self) {
        // SIGTERM first so the process can shut down cleanly, then make sure.
        let _ = Command::new("kill")
            .arg(self.child.id().to_string())
            .status();
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        tracing::warn!(process = self.name, "did not stop; killing it");
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A sibling binary of this one (same target folder).
pub(crate) fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let path = exe.with_file_name(name);
    if !path.exists() {
        bail!(
            "{} is missing next to {}: build it first (scripts/demo does)",
            name,
            exe.display()
        );
    }
    Ok(path)
}

/// Spawns `cmd` tied to this process: the child gets SIGTERM when the launcher dies, however
/// it dies (Linux's parent-death signal), so that no drive simulator or controller keeps running
/// after a killed launcher.
pub(crate) fn spawn_tied(cmd: &mut Command) -> std::io::Result<Child> {
    use std::os::unix::process::CommandExt;
    // SAFETY: the closure runs in the forked child before exec and calls only prctl(2), which
    // is async-signal-safe; it allocates nothing and touches no lock.
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
                .map_err(std::io::Error::from)
        });
    }
    cmd.spawn()
}

/// Which output of a child carries its ready line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Output {
    /// Its stdout (stderr inherited); the later stdout lines come through the channel.
    Stdout,
    /// Its stderr (stdout discarded), every line forwarded to ours as `[name] line`.
    Stderr,
}

/// A started child and what its ready line said.
pub(crate) struct Started {
    /// The child.
    pub(crate) process: Process,
    /// The ready line, or `None` when none came within the wait (the child still runs).
    pub(crate) ready: Option<String>,
    /// The lines of `output` after the ready line.
    pub(crate) lines: Receiver<String>,
}

/// Starts `cmd` as `name` and waits up to `wait` for a line of `output` for which `is_ready`
/// holds. An error when the child cannot start or ends before that line; when the wait passes
/// first, [`Started::ready`] is `None` and the caller decides.
pub(crate) fn start(
    name: &'static str,
    mut cmd: Command,
    output: Output,
    wait: Duration,
    is_ready: impl Fn(&str) -> bool,
) -> Result<Started> {
    match output {
        Output::Stdout => cmd.stdout(Stdio::piped()),
        Output::Stderr => cmd.stdout(Stdio::null()).stderr(Stdio::piped()),
    };
    let mut child = spawn_tied(&mut cmd).with_context(|| format!("starting {name}"))?;
    let stream: Box<dyn Read + Send> = match output {
        Output::Stdout => Box::new(child.stdout.take().expect("piped")),
        Output::Stderr => Box::new(child.stderr.take().expect("piped")),
    };
    let (tx, lines) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            if output == Output::Stderr {
                eprintln!("[{name}] {line}");
            }
            // The receiver may be gone (nobody reads the later lines): keep forwarding.
            let _ = tx.send(line);
        }
    });
    let process = Process { name, child };
    let deadline = Instant::now() + wait;
    let ready = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(l) if is_ready(&l) => break Some(l),
            Ok(_) => {}
            Err(RecvTimeoutError::Timeout) => break None,
            Err(RecvTimeoutError::Disconnected) => bail!("{name} ended before it was ready"),
        }
    };
    Ok(Started {
        process,
        ready,
        lines,
    })
}

/// [`start`] for a child that must say `ready` on stdout within `wait`.
pub(crate) fn start_ready(
    name: &'static str,
    cmd: Command,
    wait: Duration,
) -> Result<(Process, Receiver<String>)> {
    let s = start(name, cmd, Output::Stdout, wait, |l| l == "ready")?;
    if s.ready.is_none() {
        bail!("{name} was not ready within {} s", wait.as_secs());
    }
    Ok((s.process, s.lines))
}
