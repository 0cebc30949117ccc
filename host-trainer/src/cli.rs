//! Command-line definitions of the `host-trainer` binary; one variant per subcommand.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Training of spiking actors with TD3 on the Gymnasium MuJoCo v4 tasks.
#[derive(Debug, Parser)]
#[command(name = "host-trainer", version, about)]
pub struct Cli {
    /// The subcommand; without one, a short overview is printed.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Replay a start state and actions on an env and print one JSON line per step.
    ///
    /// FILE holds {"qpos": [...], "qvel": [...], "actions": [[...], ...], "options": {...}}
    /// ("options" may be absent). Each step prints {"obs": [...], "reward": R, "terminated": B,
    /// "truncated": B}; the replay stops after the first terminated or truncated step. Floats are
    /// printed in their shortest round-trip form.
    EnvReplay {
        /// Gymnasium id of the env, e.g. Hopper-v4.
        #[arg(long)]
        env: String,
        /// The JSON input file.
        #[arg(long)]
        input: PathBuf,
    },
}
