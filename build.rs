//! Checks that MuJoCo has been set up and lets every binary, test and
//! example of this crate find it at run time without LD_LIBRARY_PATH (and
//! an installed binary find the copy scripts/install puts beside it); and
//! names the commit the binary is built from (`DELAYLAB_COMMIT`), which
//! checkpoints record.
use std::path::PathBuf;
use std::process::Command;

/// `git` in the crate's folder, its output if it ran and succeeded.
fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// The short commit, with `-dirty` when tracked files differ from it;
/// `unknown` outside a git checkout (a packaged source, no git).
fn commit() -> String {
    match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(commit) if !commit.is_empty() => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{commit}-dirty") } else { commit }
        }
        _ => "unknown".to_string(),
    }
}

fn main() {
    // The commit changes with HEAD and the branches; being dirty with the
    // sources (whose edits rebuild the crate anyway). Only paths that exist:
    // cargo reruns the script on every build for one that does not.
    for path in [
        ".git/HEAD",
        ".git/refs/heads",
        ".git/packed-refs",
        "src",
        "crates",
        "Cargo.toml",
        "Cargo.lock",
    ] {
        if std::path::Path::new(path).exists() {
            println!("cargo::rerun-if-changed={path}");
        }
    }
    println!("cargo::rustc-env=DELAYLAB_COMMIT={}", commit());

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
    // Where the binary looks for libmujoco, in order: beside itself, in
    // `../lib/delaylab` (where scripts/install puts it, so an installed or
    // copied binary runs anywhere), then in this checkout's .deps (so a
    // build runs from any folder without LD_LIBRARY_PATH). `$ORIGIN` is the
    // binary's own folder, read by the loader.
    println!(
        "cargo::rustc-link-arg=-Wl,-rpath,$ORIGIN:$ORIGIN/../lib/delaylab:{}",
        dir.display()
    );
}
