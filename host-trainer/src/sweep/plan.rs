//! A sweep plan: tasks × methods × seeds with budgets and overrides, read from TOML and checked
//! whole before anything runs; every run gets a deterministic id and a resolved configuration.

use crate::config::TrainConfig;
use crate::method::Method;
use mujoco_tasks::ENV_NAMES;
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use toml::Spanned;

/// Why a plan was refused; the message names the file, line and key.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The file could not be read.
    #[error("cannot read plan {path}: {source}")]
    Io {
        /// Plan file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Syntax, an unknown key or a wrong type (toml's message carries line and column).
    #[error("plan {path}: {message}")]
    Parse {
        /// Plan file.
        path: String,
        /// toml's message.
        message: String,
    },
    /// A value that no sweep can use.
    #[error("plan {path}, line {line}, `{key}`: {message}")]
    Invalid {
        /// Plan file.
        path: String,
        /// 1-based line of the offending key or value.
        line: usize,
        /// The key.
        key: String,
        /// What is wrong.
        message: String,
    },
}

/// Slurm settings of a plan (each may also be given as a flag of `sweep`).
#[derive(Clone, Debug, Default, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmSettings {
    /// `--partition`.
    pub partition: Option<String>,
    /// `--account`.
    pub account: Option<String>,
    /// `--qos`.
    pub qos: Option<String>,
    /// `--time` per array task, e.g. `"48:00:00"`.
    pub time: Option<String>,
    /// `--mem` per array task, e.g. `"8G"`.
    pub mem: Option<String>,
    /// Array tasks running at once (the `%P` throttle).
    pub max_parallel: Option<usize>,
    /// Requeues per array task after a preemption signal.
    pub max_restarts: Option<u32>,
    /// Extra `#SBATCH` lines, e.g. `["--constraint=avx2"]`.
    #[serde(default)]
    pub extra: Vec<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanFile {
    out: Spanned<String>,
    tasks: Spanned<Vec<Spanned<String>>>,
    methods: Spanned<Vec<Spanned<String>>>,
    seeds: Spanned<toml::Value>,
    steps: Spanned<toml::Value>,
    start_steps: Option<Spanned<toml::Value>>,
    #[serde(default)]
    train: Option<Spanned<toml::Table>>,
    #[serde(default)]
    method: BTreeMap<String, Spanned<toml::Table>>,
    #[serde(default)]
    task: BTreeMap<String, Spanned<toml::Table>>,
    #[serde(default)]
    slurm: SlurmSettings,
}

/// One run of a sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Run {
    /// `task__method__sN`, also its folder's name.
    pub id: String,
    /// Gymnasium task id.
    pub task: String,
    /// The method.
    pub method: Method,
    /// Seed.
    pub seed: u64,
    /// Its resolved configuration (folder, budget and seed included).
    pub config: TrainConfig,
}

/// A checked plan and its runs, by task, then seed, then method: a sweep stopped part-way has
/// every method at (nearly) the same number of seeds.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The plan file.
    pub path: PathBuf,
    /// CRC-32 of the plan file's bytes, as 8 hex digits.
    pub hash: String,
    /// Output folder: one sub-folder per run.
    pub out: PathBuf,
    /// The runs.
    pub runs: Vec<Run>,
    /// Slurm settings.
    pub slurm: SlurmSettings,
}

/// 1-based line of byte offset `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    text[..at.min(text.len())].matches('\n').count() + 1
}

/// Most seeds a `{ first, count }` may ask for (a bound against a typo allocating without end).
const MAX_SEEDS: i64 = 10_000;

/// An integer, or a table of integers by task with an optional `default`.
fn per_task(
    v: &Spanned<toml::Value>,
    key: &str,
    task: &str,
    err: &dyn Fn(usize, &str, String) -> PlanError,
) -> Result<u64, PlanError> {
    let line = v.span().start;
    let int = |x: &toml::Value, k: &str| -> Result<u64, PlanError> {
        match x.as_integer() {
            Some(i) if i >= 0 => Ok(i as u64),
            _ => Err(err(
                line,
                k,
                format!("expected a non-negative integer, got {x}"),
            )),
        }
    };
    match v.get_ref() {
        toml::Value::Table(t) => {
            for k in t.keys() {
                if k != "default" && !ENV_NAMES.contains(&k.as_str()) {
                    return Err(err(
                        line,
                        &format!("{key}.{k}"),
                        format!("unknown task; tasks are {}", ENV_NAMES.join(", ")),
                    ));
                }
            }
            match t.get(task).or_else(|| t.get("default")) {
                Some(x) => int(x, &format!("{key}.{task}")),
                None => Err(err(
                    line,
                    key,
                    format!("no value for {task} and no `default`"),
                )),
            }
        }
        other => int(other, key),
    }
}

fn seeds(
    v: &Spanned<toml::Value>,
    err: &dyn Fn(usize, &str, String) -> PlanError,
) -> Result<Vec<u64>, PlanError> {
    let at = v.span().start;
    let bad = || {
        err(
            at,
            "seeds",
            "expected a list of seeds or { first = N, count = M }".into(),
        )
    };
    match v.get_ref() {
        toml::Value::Array(a) => a
            .iter()
            .map(|x| x.as_integer().filter(|&i| i >= 0).map(|i| i as u64))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(bad),
        toml::Value::Table(t) => {
            if t.keys().any(|k| k != "first" && k != "count") {
                return Err(bad());
            }
            let first = t.get("first").map_or(Some(0), |x| x.as_integer());
            let count = t.get("count").and_then(|x| x.as_integer());
            match (first, count) {
                (Some(f), Some(c)) if f >= 0 && (0..=MAX_SEEDS).contains(&c) => {
                    let end = f.checked_add(c).ok_or_else(bad)?;
                    Ok((f as u64..end as u64).collect())
                }
                _ => Err(bad()),
            }
        }
        _ => Err(bad()),
    }
}

/// Merges `src` into `dst`, recursing into sub-tables (so `[train.td3] tau` keeps the other keys).
fn merge(dst: &mut toml::Table, src: &toml::Table) {
    for (k, v) in src {
        match (dst.get_mut(k), v) {
            (Some(toml::Value::Table(d)), toml::Value::Table(s)) => merge(d, s),
            _ => {
                dst.insert(k.clone(), v.clone());
            }
        }
    }
}

/// The line of `key` in the table whose header starts at `span.start` (the header's line if the
/// key is not found before the next header).
fn key_line(text: &str, span: std::ops::Range<usize>, key: &str) -> usize {
    let start = span.start.min(text.len());
    let mut at = start;
    for (n, l) in text[start..].split_inclusive('\n').enumerate() {
        let t = l.trim_start();
        if n > 0 && t.starts_with('[') {
            break;
        }
        if t.strip_prefix(key)
            .is_some_and(|r| r.trim_start().starts_with('=') || r.starts_with('.'))
        {
            return line_of(text, at);
        }
        at += l.len();
    }
    line_of(text, start)
}

impl Plan {
    /// Reads and checks the plan at `path`; nothing is written.
    pub fn load(path: &Path) -> Result<Plan, PlanError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlanError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Plan::parse(&text, path)
    }

    /// Checks the plan `text`, read from `path` (which names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Plan, PlanError> {
        let name = path.display().to_string();
        let err = |at: usize, key: &str, message: String| PlanError::Invalid {
            path: name.clone(),
            line: line_of(text, at),
            key: key.to_string(),
            message,
        };
        let file: PlanFile = toml::from_str(text).map_err(|e| PlanError::Parse {
            path: name.clone(),
            message: e.to_string(),
        })?;
        let mut tasks = Vec::new();
        for t in file.tasks.get_ref() {
            if !ENV_NAMES.contains(&t.get_ref().as_str()) {
                return Err(err(
                    t.span().start,
                    "tasks",
                    format!(
                        "unknown task {:?}; tasks are {}",
                        t.get_ref(),
                        ENV_NAMES.join(", ")
                    ),
                ));
            }
            tasks.push(t.get_ref().clone());
        }
        let mut methods = Vec::new();
        for m in file.methods.get_ref() {
            let method = Method::from_name(m.get_ref()).ok_or_else(|| {
                let names: Vec<_> = Method::ALL.iter().map(|m| m.name()).collect();
                err(
                    m.span().start,
                    "methods",
                    format!(
                        "unknown method {:?}; methods are {}",
                        m.get_ref(),
                        names.join(", ")
                    ),
                )
            })?;
            methods.push(method);
        }
        let seeds = seeds(&file.seeds, &err)?;
        for (what, empty, at) in [
            ("tasks", tasks.is_empty(), file.tasks.span().start),
            ("methods", methods.is_empty(), file.methods.span().start),
            ("seeds", seeds.is_empty(), file.seeds.span().start),
        ] {
            if empty {
                return Err(err(at, what, "the grid is empty".into()));
            }
        }
        for (k, t) in &file.method {
            if Method::from_name(k).is_none() || !methods.iter().any(|m| m.name() == k) {
                return Err(err(
                    t.span().start,
                    &format!("method.{k}"),
                    "overrides a method the plan does not list".into(),
                ));
            }
        }
        for (k, t) in &file.task {
            if !tasks.contains(k) {
                return Err(err(
                    t.span().start,
                    &format!("task.{k}"),
                    "overrides a task the plan does not list".into(),
                ));
            }
        }
        // Each override key on its own, so that a bad one is named with its line.
        let tables = file
            .train
            .iter()
            .map(|t| ("train".to_string(), t))
            .chain(file.method.iter().map(|(k, t)| (format!("method.{k}"), t)))
            .chain(file.task.iter().map(|(k, t)| (format!("task.{k}"), t)));
        let reserved = [
            "env",
            "actor",
            "target",
            "seed",
            "steps",
            "start_steps",
            "out",
        ];
        for (prefix, table) in tables {
            for (k, v) in table.get_ref() {
                let line = key_line(text, table.span(), k);
                let key = format!("{prefix}.{k}");
                let invalid = |message: String| PlanError::Invalid {
                    path: name.clone(),
                    line,
                    key: key.clone(),
                    message,
                };
                if reserved.contains(&k.as_str()) {
                    return Err(invalid(
                        "set by the plan's grid and budgets, not by an override".into(),
                    ));
                }
                let mut one = toml::Table::new();
                one.insert(k.clone(), v.clone());
                TrainConfig::resolve(None, &one).map_err(|e| invalid(e.to_string()))?;
            }
        }

        let out = PathBuf::from(file.out.get_ref());
        let mut runs = Vec::new();
        let mut ids = BTreeSet::new();
        for task in &tasks {
            let budget = per_task(&file.steps, "steps", task, &err)?;
            let start = match &file.start_steps {
                Some(v) => per_task(v, "start_steps", task, &err)?,
                None => {
                    TrainConfig::paper(task, methods[0].preset().0, methods[0].preset().1)
                        .start_steps
                }
            };
            if budget <= start {
                return Err(err(
                    file.steps.span().start,
                    "steps",
                    format!(
                        "{task}: a budget of {budget} env steps is not above its {start} start steps"
                    ),
                ));
            }
            for &seed in &seeds {
                for &method in &methods {
                    let id = format!("{task}__{}__s{seed}", method.name());
                    if !ids.insert(id.clone()) {
                        return Err(err(
                            file.seeds.span().start,
                            "seeds",
                            format!("two runs would share the id {id}"),
                        ));
                    }
                    let (actor, target) = method.preset();
                    let mut t = toml::Table::new();
                    if let Some(train) = &file.train {
                        merge(&mut t, train.get_ref());
                    }
                    if let Some(m) = file.method.get(method.name()) {
                        merge(&mut t, m.get_ref());
                    }
                    if let Some(tt) = file.task.get(task) {
                        merge(&mut t, tt.get_ref());
                    }
                    let set = |t: &mut toml::Table, k: &str, v: toml::Value| {
                        t.insert(k.into(), v);
                    };
                    set(&mut t, "env", task.clone().into());
                    set(&mut t, "actor", actor.name().into());
                    set(
                        &mut t,
                        "target",
                        toml::Value::try_from(target).expect("an enum"),
                    );
                    set(&mut t, "seed", (seed as i64).into());
                    set(&mut t, "start_steps", (start as i64).into());
                    set(&mut t, "steps", ((budget - start) as i64).into());
                    let dir = out.join(&id);
                    set(&mut t, "out", dir.display().to_string().into());
                    let config = TrainConfig::resolve(None, &t)
                        .map_err(|e| err(file.out.span().start, &id, e.to_string()))?;
                    runs.push(Run {
                        id,
                        task: task.clone(),
                        method,
                        seed,
                        config,
                    });
                }
            }
        }
        Ok(Plan {
            path: path.to_path_buf(),
            hash: format!("{:08x}", snn_core::crc32(text.as_bytes())),
            out,
            runs,
            slurm: file.slurm,
        })
    }

    /// The run called `id`.
    pub fn run(&self, id: &str) -> Option<&Run> {
        self.runs.iter().find(|r| r.id == id)
    }
}
