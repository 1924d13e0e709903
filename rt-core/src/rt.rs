//! Real-time set-up of the calling thread and the monotonic clock the servo loop sleeps on:
//! `mlockall`, `SCHED_FIFO` priority and CPU pinning, each optional, each degrading to a clear
//! warning where the process lacks the permission (not root, no `CAP_SYS_NICE`, no
//! `RLIMIT_RTPRIO`, no `RLIMIT_MEMLOCK`), so the loop still runs on a development machine.
//!
//! Not real-time itself: call [`prepare_thread`] once, before the loop.

use std::time::Duration;

/// What to ask of the kernel for the servo thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RtRequest {
    /// Lock all current and future memory (`mlockall(MCL_CURRENT | MCL_FUTURE)`): no page faults
    /// in the loop.
    pub lock_memory: bool,
    /// `SCHED_FIFO` at this priority (1..=99; ros2_control uses 50).
    pub fifo_priority: Option<i32>,
    /// Pin the thread to this CPU (isolate it with `isolcpus`/`nohz_full` on the kernel line).
    pub cpu: Option<usize>,
}

/// What the kernel granted; each `Err` holds the warning to log.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RtGranted {
    /// Memory locked.
    pub memory_locked: Option<Result<(), String>>,
    /// `SCHED_FIFO` granted.
    pub fifo: Option<Result<(), String>>,
    /// Pinned.
    pub pinned: Option<Result<(), String>>,
}

impl RtGranted {
    /// The warnings, one per refused request.
    pub fn warnings(&self) -> impl Iterator<Item = &str> {
        [&self.memory_locked, &self.fifo, &self.pinned]
            .into_iter()
            .filter_map(|r| {
                r.as_ref()
                    .and_then(|r| r.as_ref().err())
                    .map(String::as_str)
            })
    }
}

fn os_error(what: &str, hint: &str) -> String {
    format!(
        "{what} refused ({}); {hint}",
        std::io::Error::last_os_error()
    )
}

/// Applies `req` to the calling thread. Never fails: what the kernel refuses is reported in the
/// result (and should be logged as a warning; the loop then runs with ordinary scheduling).
pub fn prepare_thread(req: &RtRequest) -> RtGranted {
    let mut granted = RtGranted::default();
    if req.lock_memory {
        // SAFETY: mlockall takes flags only and affects the whole process's mappings.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        granted.memory_locked = Some(if rc == 0 {
            Ok(())
        } else {
            Err(os_error(
                "mlockall",
                "raise RLIMIT_MEMLOCK (ulimit -l unlimited, or LimitMEMLOCK=infinity in the systemd unit)",
            ))
        });
    }
    if let Some(cpu) = req.cpu.filter(|&c| c >= libc::CPU_SETSIZE as usize) {
        granted.pinned = Some(Err(format!(
            "pinning to CPU {cpu} refused: beyond the {} CPUs a cpu_set_t holds",
            libc::CPU_SETSIZE
        )));
    } else if let Some(cpu) = req.cpu {
        // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET write inside it; the call reads it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_ZERO(&mut set);
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        granted.pinned = Some(if rc == 0 {
            Ok(())
        } else {
            Err(os_error(
                &format!("pinning to CPU {cpu}"),
                "check the CPU exists and is allowed",
            ))
        });
    }
    if let Some(priority) = req.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is a valid sched_param; 0 names the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        granted.fifo = Some(if rc == 0 {
            Ok(())
        } else {
            Err(os_error(
                &format!("SCHED_FIFO priority {priority}"),
                "run as root, grant CAP_SYS_NICE, or set an rtprio limit (e.g. `@realtime - rtprio 99` in /etc/security/limits.conf)",
            ))
        });
    }
    granted
}

/// Nanoseconds on `CLOCK_MONOTONIC` (never jumps with the wall clock).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write into.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC` (absolute: `clock_nanosleep` with
/// `TIMER_ABSTIME`, so the period does not drift with the loop's own run time). Real-time safe:
/// one syscall, repeated only when a signal interrupts it.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// A period as nanoseconds.
pub fn period_ns(period: Duration) -> u64 {
    u64::try_from(period.as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_reaches_its_deadline() {
        let start = monotonic_ns();
        sleep_until_ns(start + 2_000_000);
        assert!(monotonic_ns() >= start + 2_000_000);
        // A deadline in the past returns at once.
        let t = monotonic_ns();
        sleep_until_ns(t - 1_000_000);
        assert!(monotonic_ns() - t < 50_000_000);
    }

    #[test]
    fn refused_requests_become_warnings_not_failures() {
        // A priority no kernel accepts, and a CPU that does not exist.
        let g = prepare_thread(&RtRequest {
            lock_memory: false,
            fifo_priority: Some(1000),
            cpu: Some(1023),
        });
        assert_eq!(g.warnings().count(), 2, "{g:?}");
        assert!(
            g.warnings().any(|w| w.contains("SCHED_FIFO priority 1000")),
            "{g:?}"
        );
        let g = prepare_thread(&RtRequest {
            cpu: Some(1 << 20),
            ..RtRequest::default()
        });
        assert!(g.warnings().any(|w| w.contains("beyond")), "{g:?}");
        assert!(
            prepare_thread(&RtRequest::default())
                .warnings()
                .next()
                .is_none()
        );
    }
}
