//! Points the binaries, tests and examples of this crate at the libtorch they were linked
//! against, so they run without `LD_LIBRARY_PATH`. torch-sys (`links = "tch"`) exports the
//! folder it linked from as `DEP_TCH_LIBTORCH_LIB`; with `LIBTORCH_USE_PYTORCH=1` that is the
//! `torch/lib` folder of the project venv (scripts/setup-python).

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        println!("cargo:rustc-env=VCA_LIBTORCH_LIB={dir}");
    }
}
