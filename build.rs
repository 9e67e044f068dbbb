//! Checks that MuJoCo has been set up and lets every binary, test and
//! example of this crate find it at run time without LD_LIBRARY_PATH.
use std::path::PathBuf;

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from) else {
        panic!(
            "MUJOCO_DYNAMIC_LINK_DIR is not set; build from the repository root so that \
             .cargo/config.toml applies, after running scripts/setup"
        );
    };
    let lib = dir.join("libmujoco.so");
    println!("cargo::rerun-if-changed={}", lib.display());
    if !lib.is_file() {
        panic!(
            "MuJoCo 3.17.0 is not set up ({} is missing). Run `scripts/setup` from the \
             repository root once (it fetches the mujoco==3.17.0 wheel with pip and unpacks \
             only the library), then build again.",
            lib.display()
        );
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
}
