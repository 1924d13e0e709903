//! # vca-ml-worker: the tracker and the policy on libtorch
//!
//! Links libtorch, as only vca-ml-eval also does (through `tch` 0.26, which needs libtorch
//! 2.13.0; `scripts/setup-python` provides it from PyPI and `scripts/cargo-torch` runs cargo
//! with it). rt-core and everything it needs build without it.
//!
//! Where to start reading: [`device`] (which device the models run on), then [`policy::act`]
//! (LeRobot's ACT on tch, loadable from LeRobot checkpoints). The SAM2-family tracker,
//! the ACT/VCA policy, training and the zenoh service (`vca-ml`) build on it.

pub mod device;
pub mod policy;
pub mod service;
pub mod state_dict;
pub mod tracker;
pub mod train;

/// The libtorch version tch 0.26 is built against (torch-sys checks it at build time).
pub const LIBTORCH_VERSION: &str = "2.13.0";

/// The folder of the libtorch this crate was linked against (from tch's build script), if known.
pub fn libtorch_lib_dir() -> Option<&'static str> {
    option_env!("VCA_LIBTORCH_LIB")
}
