//! Sweeps: a plan of tasks × methods × seeds run on this machine or on a Slurm cluster, each run
//! in its own folder with markers that say where it stands.
//!
//! - [`plan`]: the plan file, checked whole, and its runs with ids `task__method__sN`;
//! - [`runner`]: one run, started or resumed idempotently (both executors call it);
//! - [`local`]: J runs at a time as child processes; [`slurm`]: one job-array script;
//! - [`status`]: a run's state read from its folder, for every executor.

pub mod local;
pub mod plan;
pub mod runner;
pub mod slurm;
pub mod status;

pub use plan::{Plan, PlanError, Run, SlurmSettings};
pub use runner::{EXIT_REQUEUE, Outcome, run_one};
pub use status::{RunStatus, State, run_status, status_table, sweep_status};
