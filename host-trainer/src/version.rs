//! The trainer's version as recorded in run folders and model files.

use std::process::Command;

/// `host-trainer 0.1.0 (git 1a2b3c4d5e6f)`, with `-dirty` for uncommitted changes; the git part
/// only where the source tree is a git checkout and git is installed.
pub fn trainer_version() -> String {
    let base = format!("host-trainer {}", env!("CARGO_PKG_VERSION"));
    match git_commit() {
        Some(c) => format!("{base} (git {c})"),
        None => base,
    }
}

/// The commit of the source tree this binary was built from, if it can be read.
pub fn git_commit() -> Option<String> {
    let dir = env!("CARGO_MANIFEST_DIR");
    let git = |args: &[&str]| {
        Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .ok()
    };
    let head = git(&["rev-parse", "--short=12", "HEAD"]).filter(|o| o.status.success())?;
    let commit = String::from_utf8(head.stdout).ok()?.trim().to_string();
    let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
        .is_some_and(|o| o.status.success() && !o.stdout.is_empty());
    Some(if dirty {
        format!("{commit}-dirty")
    } else {
        commit
    })
}
