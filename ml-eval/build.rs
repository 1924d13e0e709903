//! Points this crate's binary and tests at the libtorch they were linked against (torch-sys
//! exports its folder as `DEP_TCH_LIBTORCH_LIB`), so they run without `LD_LIBRARY_PATH`, as
//! vca-ml-worker's do.

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
