//! The trainer's version as recorded in run folders and model files.

/// `host-trainer 0.1.0 (git 1a2b3c4d5e6f)`, with `-dirty` for uncommitted changes; the git part
/// only where the trainer was built from a git checkout with git installed.
pub fn trainer_version() -> String {
    let base = format!("host-trainer {}", env!("CARGO_PKG_VERSION"));
    match git_commit() {
        Some(c) => format!("{base} (git {c})"),
        None => base,
    }
}

/// The commit of the source tree this binary was built from (read by the build script).
pub fn git_commit() -> Option<String> {
    Some(env!("HOST_TRAINER_GIT").to_owned()).filter(|c| !c.is_empty())
}
