//! The `host-trainer` binary.

mod cli;

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use anyhow::Context;
use clap::{CommandFactory, Parser};
use host_trainer::env::{self, ReplayInput};
use serde::Serialize;

use cli::{Cli, Command};

/// One output line of `env-replay`.
#[derive(Serialize)]
struct ReplayLine<'a> {
    obs: &'a [f64],
    reward: f64,
    terminated: bool,
    truncated: bool,
}

fn env_replay(name: &str, input: &Path) -> anyhow::Result<()> {
    let text = fs::read_to_string(input).with_context(|| format!("reading {}", input.display()))?;
    let input: ReplayInput =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", input.display()))?;
    let mut env = env::make_with(name, &input.options)?;
    let results = env::replay(env.as_mut(), &input.qpos, &input.qvel, &input.actions)?;
    let mut out = BufWriter::new(io::stdout().lock());
    for r in &results {
        let line = ReplayLine {
            obs: &r.obs,
            reward: r.reward,
            terminated: r.terminated,
            truncated: r.truncated,
        };
        serde_json::to_writer(&mut out, &line)?;
        writeln!(out)?;
    }
    out.flush()?;
    Ok(())
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Some(Command::EnvReplay { env, input }) => env_replay(&env, &input),
        None => {
            println!("host-trainer: no subcommand given.\n");
            Cli::command().print_help()?;
            Ok(())
        }
    }
}
