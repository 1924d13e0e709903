//! Helpers the VCA-rs test suites share. No dependencies, so any crate can take it as a
//! dev-dependency.

use std::path::{Path, PathBuf};

pub mod sim_config;

/// The value of the `name value unit` line starting with `name ` in `out` (the figures the
/// binaries print); panics naming the figure and showing `out` when there is none.
pub fn figure(out: &str, name: &str) -> f64 {
    out.lines()
        .find_map(|l| {
            l.strip_prefix(name)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no figure {name} in:\n{out}"))
}

/// The stdout of a `vca demo` (or any scripted session) run that must have succeeded: fails
/// with `what`, its stdout and its stderr otherwise, and prints the stdout for the test log.
pub fn succeeded(out: &std::process::Output, what: &str) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{what} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{stdout}");
    stdout
}

/// Asserts that `vca demo` (its stdout) reports no chunk rejected for its contents: none
/// `malformed`, `non_finite`, `wrong_dimension` or `out_of_range`. (A chunk that arrived after
/// its last action's tick is refused as stale: the worker's latency, not its contents.)
pub fn assert_no_chunk_refused_for_its_contents(stdout: &str) {
    for reason in ["malformed", "non_finite", "wrong_dimension", "out_of_range"] {
        assert_eq!(demo_rejected_for(stdout, reason), 0, "{reason}:\n{stdout}");
    }
}

/// How many chunks `vca demo` reports rejected for `reason` (`malformed`, `non_finite`,
/// `wrong_dimension`, `out_of_range`, ...) in its `rejected chunks by reason:` line; 0 when
/// the line is absent, which the demo prints whenever any chunk was rejected (its
/// `demo_chunks_rejected` figure must then be 0).
pub fn demo_rejected_for(stdout: &str, reason: &str) -> u64 {
    let Some(line) = stdout
        .lines()
        .find_map(|l| l.strip_prefix("rejected chunks by reason: "))
    else {
        assert_eq!(figure(stdout, "demo_chunks_rejected "), 0.0, "{stdout}");
        return 0;
    };
    line.split(", ")
        .find_map(|kv| kv.strip_prefix(reason)?.trim().parse().ok())
        .unwrap_or_else(|| panic!("no {reason} in {line}"))
}

/// The workspace root (the folder of the root `Cargo.toml` and `Cargo.lock`).
///
/// Found at run time from `CARGO_MANIFEST_DIR`, which cargo and nextest set for every test
/// binary, by walking up to the folder holding `Cargo.lock`: a build reused from a clone at
/// another path (a shared target dir) must not point the tests at that old clone. Falls back
/// to where this crate was compiled.
pub fn workspace_root() -> PathBuf {
    let compiled = Path::new(env!("CARGO_MANIFEST_DIR"));
    let start = std::env::var_os("CARGO_MANIFEST_DIR").map(PathBuf::from);
    start
        .iter()
        .flat_map(|dir| dir.ancestors())
        .find(|dir| dir.join("Cargo.lock").is_file())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| {
            compiled
                .parent()
                .expect("test-support sits in the workspace root")
                .to_path_buf()
        })
}

/// The Python that runs an oracle check (`what`, for messages): `VCA_PYTHON`, else the project
/// venv (`.venv/bin/python`, made by `scripts/setup-python`). `None` when `VCA_SKIP_PY_ORACLES=1`
/// asks to skip the Python oracles on purpose (e.g. on an arm controller without Python).
///
/// # Panics
/// When neither exists and skipping was not asked for: a missing oracle is a failure, not a pass.
pub fn oracle_python(what: &str) -> Option<PathBuf> {
    if std::env::var_os("VCA_SKIP_PY_ORACLES").is_some_and(|v| v == "1") {
        eprintln!("VCA_SKIP_PY_ORACLES=1: skipping {what}");
        return None;
    }
    let python = std::env::var_os("VCA_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    assert!(
        python.exists(),
        "no Python for {what} at {}: run scripts/setup-python, set VCA_PYTHON, or set \
         VCA_SKIP_PY_ORACLES=1 to skip it deliberately",
        python.display()
    );
    Some(python)
}

/// A script of `python/crosscheck/`.
pub fn crosscheck_script(name: &str) -> PathBuf {
    workspace_root().join("python/crosscheck").join(name)
}

/// The Python of an oracle's own venv (`what`, for messages): runs `python/crosscheck/<setup>`
/// (e.g. `setup-lerobot-venv`, which makes the venv once and prints its path on its last line)
/// and returns its `bin/python`. `None` when `VCA_SKIP_PY_ORACLES=1` asks to skip the Python
/// oracles on purpose.
///
/// # Panics
/// When the setup script fails (a missing oracle is a failure, not a pass).
pub fn oracle_venv_python(setup: &str, what: &str) -> Option<PathBuf> {
    if std::env::var_os("VCA_SKIP_PY_ORACLES").is_some_and(|v| v == "1") {
        eprintln!("VCA_SKIP_PY_ORACLES=1: skipping {what}");
        return None;
    }
    let setup = crosscheck_script(setup);
    let out = std::process::Command::new(&setup)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", setup.display()));
    assert!(
        out.status.success(),
        "{} failed (set VCA_SKIP_PY_ORACLES=1 to skip the Python oracles deliberately):\n{}",
        setup.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let venv = String::from_utf8_lossy(&out.stdout).into_owned();
    let venv = venv
        .lines()
        .last()
        .expect("the venv path on the setup's last line");
    Some(Path::new(venv.trim()).join("bin/python"))
}

mod counting {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    /// A global allocator that forwards to `System` and counts, per thread: every call
    /// (allocations, reallocations and frees) in [`allocator_calls`], and allocations made inside
    /// [`allocations_in`]. Per thread, so tests running in parallel cannot blame each other.
    /// Install it in a test binary with
    /// `#[global_allocator] static A: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;`.
    #[derive(Debug, Clone, Copy, Default)]
    pub struct CountingAlloc;

    thread_local! {
        static COUNTING: Cell<bool> = const { Cell::new(false) };
        static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
        static CALLS: Cell<u64> = const { Cell::new(0) };
    }

    fn note(allocation: bool) {
        let _ = CALLS.try_with(|c| c.set(c.get() + 1));
        if allocation && COUNTING.try_with(Cell::get).unwrap_or(false) {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        }
    }

    // SAFETY: every method forwards to `System` with the caller's arguments unchanged, so the
    // `GlobalAlloc` contract is exactly `System`'s; the counting touches only const-initialised
    // thread-local `Cell`s (which never allocate).
    unsafe impl GlobalAlloc for CountingAlloc {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            note(true);
            // SAFETY: forwarded unchanged; the caller upholds `alloc`'s contract.
            unsafe { System.alloc(layout) }
        }

        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            note(true);
            // SAFETY: as above.
            unsafe { System.alloc_zeroed(layout) }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            note(false);
            // SAFETY: `ptr` came from `System` through this allocator with this layout.
            unsafe { System.dealloc(ptr, layout) }
        }

        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            note(true);
            // SAFETY: as for `dealloc`; `new_size` is the caller's.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }

    /// Allocations (and reallocations) `f` makes on this thread (needs [`CountingAlloc`] as the
    /// global allocator).
    pub fn allocations_in(f: impl FnOnce()) -> usize {
        let before = ALLOCATIONS.with(Cell::get);
        COUNTING.with(|c| c.set(true));
        f();
        COUNTING.with(|c| c.set(false));
        ALLOCATIONS.with(Cell::get) - before
    }

    /// Allocator calls of any kind (allocate, reallocate, free) made on this thread so far.
    pub fn allocator_calls() -> u64 {
        CALLS.with(Cell::get)
    }
}

pub use counting::{CountingAlloc, allocations_in, allocator_calls};

/// Median seconds per call of `f`, for the benches: the batch size doubles until a batch takes
/// over 20 ms, then 25 batches are timed and the median per-call time is returned.
pub fn median_time_per_call(mut f: impl FnMut()) -> f64 {
    use std::time::{Duration, Instant};
    let mut batch = 1u64;
    loop {
        let t = Instant::now();
        for _ in 0..batch {
            f();
        }
        if t.elapsed() > Duration::from_millis(20) {
            break;
        }
        batch *= 2;
    }
    let mut per_call: Vec<f64> = (0..25)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..batch {
                f();
            }
            t.elapsed().as_secs_f64() / batch as f64
        })
        .collect();
    per_call.sort_by(f64::total_cmp);
    per_call[per_call.len() / 2]
}
