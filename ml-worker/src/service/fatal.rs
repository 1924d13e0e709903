//! Fatal model errors: a libtorch failure inside a forward pass surfaces as a panic in `tch`;
//! the tasks run their model calls through [`guarded`] so that such a failure is reported in
//! WorkerHealth and ends that task only (the other keeps running, the process exits non-zero
//! once no model task is left). [`Fault`] injects such a failure on purpose, for tests of that
//! path (`vca-ml --inject-fault`).

use std::panic::{AssertUnwindSafe, catch_unwind};

/// A failure injected into a model call (tests of the health path only).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The tracker's first forward pass fails.
    Tracker,
    /// The policy's first forward pass fails.
    Policy,
}

impl std::str::FromStr for Fault {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tracker" => Ok(Fault::Tracker),
            "policy" => Ok(Fault::Policy),
            other => Err(format!("unknown fault {other:?} (tracker, policy)")),
        }
    }
}

/// Runs `f`, turning a panic (a libtorch error inside `tch`, or an injected fault) into an
/// error message.
pub fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|payload| {
        payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| (*s).to_owned()))
            .unwrap_or_else(|| "panic without a message".into())
    })
}

/// The first line of a failure message (libtorch's messages carry a C++ backtrace after the
/// first line, escaped as `\n` inside tch's `Torch("...")`), at most 300 characters.
pub fn first_line(message: &str) -> String {
    let line = message.lines().next().unwrap_or("");
    let line = line.split("\\n").next().unwrap_or(line);
    line.chars().take(300).collect()
}

/// Panics with an injected-fault message when `fault` is `Some(which)` (inside [`guarded`]).
pub fn maybe_inject(fault: Option<Fault>, which: Fault) {
    if fault == Some(which) {
        panic!("injected fault: {which:?} forward pass (--inject-fault)");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panics_become_messages() {
        assert_eq!(guarded(|| 3), Ok(3));
        let e = guarded(|| maybe_inject(Some(Fault::Policy), Fault::Policy)).unwrap_err();
        assert!(e.contains("injected fault: Policy"), "{e}");
        assert_eq!(
            guarded(|| maybe_inject(Some(Fault::Tracker), Fault::Policy)),
            Ok(())
        );
        assert!("gpu".parse::<Fault>().is_err());
        assert_eq!(
            first_line("Torch(\"bad type\\nException raised from conv\")\nmore"),
            "Torch(\"bad type"
        );
    }
}
