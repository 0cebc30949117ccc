//! Records the commit the trainer is built from (`HOST_TRAINER_GIT`), so run folders and model
//! files name the code that produced them, not whatever the checkout holds when the binary runs.

use std::path::Path;
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    Some(String::from_utf8(out.stdout).ok()?.trim().to_owned())
}

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let workspace = dir.parent().unwrap_or(dir);
    // The trainer's own sources and the crates it builds on: an edit in any of them can make the
    // tree dirty without moving HEAD.
    for src in [
        "host-trainer/src",
        "snn-core/src",
        "loop-conditions/src",
        "mujoco-tasks/src",
        "hil-link/src",
    ] {
        println!("cargo:rerun-if-changed={}", workspace.join(src).display());
    }
    let commit = git(dir, &["rev-parse", "--short=12", "HEAD"]);
    if let Some(git_dir) = git(dir, &["rev-parse", "--absolute-git-dir"]) {
        let git_dir = Path::new(&git_dir);
        println!("cargo:rerun-if-changed={}", git_dir.join("HEAD").display());
        println!("cargo:rerun-if-changed={}", git_dir.join("index").display());
        println!(
            "cargo:rerun-if-changed={}",
            git_dir.join("packed-refs").display()
        );
        if let Some(head_ref) = git(dir, &["symbolic-ref", "-q", "HEAD"]) {
            println!(
                "cargo:rerun-if-changed={}",
                git_dir.join(head_ref).display()
            );
        }
    }
    let dirty =
        git(dir, &["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let value = match commit {
        Some(c) if dirty => format!("{c}-dirty"),
        Some(c) => c,
        None => String::new(),
    };
    println!("cargo:rustc-env=HOST_TRAINER_GIT={value}");
}
