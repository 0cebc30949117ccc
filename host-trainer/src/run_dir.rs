//! The run folder: the names of its files, atomic writes, and the guard that keeps a new run from
//! overwriting the logs of an earlier one.

use std::io;
use std::path::{Path, PathBuf};

/// The resolved configuration of the run.
pub const CONFIG: &str = "config.toml";
/// Evaluation log (CSV).
pub const EVALS: &str = "evals.csv";
/// Evaluations in the ideal loop of a run trained under other loop conditions.
pub const EVALS_NOMINAL: &str = "evals-nominal.csv";
/// Training-metrics log (CSV).
pub const METRICS: &str = "metrics.csv";
/// Checkpoint of everything the run needs to continue.
pub const CHECKPOINT: &str = "checkpoint.bin";
/// The online actor at the evaluation with the highest mean return so far (a checkpoint holding
/// only the actor): TD3's returns swing by thousands between evaluations, so the last
/// checkpoint is often not the actor a user wants to deploy.
pub const BEST_ACTOR: &str = "best-actor.bin";
/// The files a run writes; any of them marks a folder as holding a run.
pub const RUN_FILES: [&str; 6] = [
    CONFIG,
    EVALS,
    EVALS_NOMINAL,
    METRICS,
    CHECKPOINT,
    BEST_ACTOR,
];

/// Which of a run's actors a command reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Snapshot {
    /// The last checkpoint's ([`CHECKPOINT`]).
    #[default]
    Last,
    /// The best-evaluated one ([`BEST_ACTOR`]).
    Best,
}

impl Snapshot {
    /// [`Snapshot::Best`] if `best` (a `--best` flag), else [`Snapshot::Last`].
    pub fn from_best(best: bool) -> Self {
        if best { Snapshot::Best } else { Snapshot::Last }
    }

    /// The file in a run folder that holds this actor.
    pub fn path(self, run: &Path) -> PathBuf {
        run.join(match self {
            Snapshot::Last => CHECKPOINT,
            Snapshot::Best => BEST_ACTOR,
        })
    }
}

/// Why a folder cannot take a new run.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// The folder is not empty: it may hold another run's results.
    #[error(
        "{dir} is not empty ({found}); continue the run in it with `host-trainer train --resume {dir}`, \
         choose another folder with --out, or pass --force to replace its run files"
    )]
    NotEmpty {
        /// The folder.
        dir: String,
        /// Some of what it holds.
        found: String,
    },
    /// The folder could not be created, listed or cleared.
    #[error("{0}")]
    Io(#[from] io::Error),
}

/// Makes `dir` ready for a new run: created if missing, refused if it holds anything, unless
/// `force`, which removes only the files a run writes ([`RUN_FILES`]) and leaves the rest.
pub fn prepare_new_run(dir: &Path, force: bool) -> Result<(), RunDirError> {
    std::fs::create_dir_all(dir).map_err(|e| with_path(e, "creating", dir))?;
    if force {
        for name in RUN_FILES {
            match std::fs::remove_file(dir.join(name)) {
                Err(e) if e.kind() != io::ErrorKind::NotFound => {
                    return Err(with_path(e, "removing", &dir.join(name)).into());
                }
                _ => {}
            }
        }
        return Ok(());
    }
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| with_path(e, "listing", dir))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    if names.is_empty() {
        return Ok(());
    }
    names.sort();
    let shown = names.iter().take(4).cloned().collect::<Vec<_>>().join(", ");
    let more = names.len().saturating_sub(4);
    Err(RunDirError::NotEmpty {
        dir: dir.display().to_string(),
        found: if more > 0 {
            format!("{shown} and {more} more")
        } else {
            shown
        },
    })
}

/// Writes `bytes` to `path` through a temporary file, an fsync and a rename (then an fsync of the
/// folder), so readers never see a partial file and a crash or power loss leaves the old or the
/// new file, never an empty one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    use std::io::Write as _;
    let tmp = tmp_path(path);
    let write = || -> io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    };
    write().map_err(|e| with_path(e, "writing", &tmp))?;
    std::fs::rename(&tmp, path).map_err(|e| with_path(e, "renaming into", path))?;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    // The rename is durable only once the folder's entry is on disk.
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| with_path(e, "syncing", dir))
}

/// A temporary name beside `path`, unique per process and call, so two writers never share one.
fn tmp_path(path: &Path) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = path
        .file_name()
        .map_or("file".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.{}.{n}.tmp", std::process::id()))
}

/// An I/O error that names what was being done to which path.
fn with_path(e: io::Error, doing: &str, path: &Path) -> io::Error {
    io::Error::new(e.kind(), format!("{doing} {}: {e}", path.display()))
}

/// The run folders among `paths`: each is a run folder (with a config.toml) or a folder of them
/// (a sweep's output, a `results/` copy), sorted within each folder.
pub fn run_folders(paths: &[PathBuf]) -> Result<Vec<PathBuf>, io::Error> {
    let mut out = Vec::new();
    for p in paths {
        if p.join(CONFIG).is_file() {
            out.push(p.clone());
            continue;
        }
        let mut sub: Vec<PathBuf> = std::fs::read_dir(p)
            .map_err(|e| with_path(e, "reading", p))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|d| d.join(CONFIG).is_file() && d.join(EVALS).is_file())
            .collect();
        if sub.is_empty() {
            return Err(io::Error::new(
                io::ErrorKind::NotFound,
                format!(
                    "{} is neither a run folder nor a folder of runs",
                    p.display()
                ),
            ));
        }
        sub.sort();
        out.extend(sub);
    }
    Ok(out)
}
