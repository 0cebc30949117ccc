//! The `host-trainer` binary.

mod cli;

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use anyhow::Context;
use clap::Parser;
use hil_link::Quant;
use host_trainer::config::TrainConfig;
use host_trainer::evaluate::{evaluate_run, mean_std};
use host_trainer::export;
use host_trainer::run_dir::{Snapshot, write_atomic};
use host_trainer::train::{self, Progress, RunControl};
use mujoco_tasks::{self as env, ReplayInput};
use serde::Serialize;
use snn_core::WeightFormat;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use cli::{Cli, Command, Executor, ExportFormat, SweepAction, SweepArgs, TableFormat, TrainArgs};
use host_trainer::sweep::{self, Plan};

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

fn train(args: &TrainArgs) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let handler_stop = Arc::clone(&stop);
    ctrlc::set_handler(move || {
        if handler_stop.swap(true, Ordering::Relaxed) {
            eprintln!("\nsecond Ctrl-C: exiting without a checkpoint");
            std::process::exit(130);
        }
        eprintln!("\nCtrl-C: checkpointing after this update (Ctrl-C again to quit now)");
    })
    .context("installing the Ctrl-C handler")?;
    let ctl = RunControl {
        progress: if args.no_progress {
            Progress::Lines
        } else {
            Progress::Bar
        },
        stop: &stop,
        halt_after: None,
        force: args.force,
    };
    let (summary, dir) = match &args.resume {
        Some(dir) => {
            let mut given = args.overrides()?;
            let changes = train::ResumeChanges {
                threads: given.remove("threads").map(|v| v.try_into()).transpose()?,
                steps: given.remove("steps").map(|v| v.try_into()).transpose()?,
            };
            if let Some(key) = given.keys().next() {
                anyhow::bail!(
                    "--resume continues a run with its stored configuration; only --threads and \
                     --steps may change (got `{key}`)"
                );
            }
            (train::resume_with(dir, &changes, &ctl)?, dir.clone())
        }
        None => {
            let file = match &args.config {
                Some(p) => Some(
                    fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
                ),
                None => None,
            };
            let cfg = TrainConfig::resolve(file.as_deref(), &args.overrides()?)?;
            println!(
                "training {} on {} (seed {}): {} random + {} training steps into {}",
                cfg.method(),
                cfg.env,
                cfg.seed,
                cfg.start_steps,
                cfg.steps,
                cfg.out.display()
            );
            (train::train(&cfg, &ctl)?, cfg.out.clone())
        }
    };
    let best = summary
        .evals
        .iter()
        .map(|e| e.return_mean)
        .fold(f64::NEG_INFINITY, f64::max);
    let last = summary.evals.last().map_or(f64::NAN, |e| e.return_mean);
    println!(
        "{} after {} env steps: last evaluation {last:.1}, best {best:.1}; {:.1} env steps/s with updates",
        if summary.interrupted {
            "stopped"
        } else {
            "done"
        },
        summary.steps,
        summary.train_steps_per_s
    );
    println!("logs and checkpoint in {}", dir.display());
    Ok(())
}

fn write_json_report(path: &Path, r: &export::ExportReport) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(r)? + "\n";
    write_atomic(path, text.as_bytes())?;
    println!("report in {}", path.display());
    Ok(())
}

/// `sweep run-one`: scheduler signals (USR1 ahead of a time limit, TERM at preemption) and
/// Ctrl-C all ask for a checkpoint after the current update; exit 75 then says "requeue me".
fn sweep_run_one(
    plan: &Path,
    index: usize,
    threads: usize,
    plan_hash: Option<&str>,
) -> anyhow::Result<()> {
    let plan = Plan::load(plan)?;
    if let Some(h) = plan_hash
        && h != plan.hash
    {
        anyhow::bail!(
            "{} changed since this job was submitted (hash {} now, {h} then): its run indices may \
             name other runs; resubmit the sweep",
            plan.path.display(),
            plan.hash
        );
    }
    let run = plan.runs.get(index).with_context(|| {
        format!(
            "{} has {} runs; there is no run {index}",
            plan.path.display(),
            plan.runs.len()
        )
    })?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [
        signal_hook::consts::SIGUSR1,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGINT,
    ] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    println!(
        "{}: {} on {}, seed {}",
        run.id,
        run.method.name(),
        run.task,
        run.seed
    );
    match sweep::run_one(&plan, run, threads, &stop)? {
        sweep::Outcome::AlreadyDone => println!("{}: already done", run.id),
        sweep::Outcome::Busy => {
            println!("{}: another process is running it", run.id);
            std::process::exit(sweep::runner::EXIT_BUSY);
        }
        sweep::Outcome::Finished => println!("{}: done", run.id),
        sweep::Outcome::Stopped => {
            println!(
                "{}: checkpointed on a signal; exiting {}",
                run.id,
                sweep::EXIT_REQUEUE
            );
            std::process::exit(sweep::EXIT_REQUEUE);
        }
    }
    Ok(())
}

fn sweep_cmd(args: &SweepArgs) -> anyhow::Result<()> {
    match &args.action {
        Some(SweepAction::Status { dir }) => {
            let runs = sweep::sweep_status(dir)
                .with_context(|| format!("reading the sweep folder {}", dir.display()))?;
            print!("{}", sweep::status_table(&runs));
            return Ok(());
        }
        Some(SweepAction::RunOne {
            plan,
            index,
            threads,
            plan_hash,
        }) => return sweep_run_one(plan, *index, *threads, plan_hash.as_deref()),
        None => {}
    }
    let path = args.plan.as_deref().context("a plan file is needed")?;
    let plan = Plan::load(path)?;
    let exe = std::env::current_exe().context("locating the host-trainer binary")?;
    let threads = args.threads_per_run.max(1);
    if args.dry_run {
        println!("| # | run | state | step | command |\n|---|---|---|---|---|");
        for (i, r) in plan.runs.iter().enumerate() {
            let st = sweep::run_status(&r.id, &r.config.out);
            println!(
                "| {i} | {} | {} | {} | `{} sweep run-one {} --index {i} --threads {threads}` |",
                r.id,
                st.state.name(),
                st.step,
                exe.display(),
                path.display()
            );
        }
        println!("\n{} runs into {}", plan.runs.len(), plan.out.display());
        return Ok(());
    }
    match args.executor {
        Executor::Local => {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            let jobs = args.jobs.unwrap_or((cores / threads).max(1));
            let stop = Arc::new(AtomicBool::new(false));
            let handler = Arc::clone(&stop);
            ctrlc::set_handler(move || {
                handler.store(true, Ordering::Relaxed);
                eprintln!(
                    "\nCtrl-C: the running runs checkpoint and stop; the same command resumes them"
                );
            })
            .context("installing the Ctrl-C handler")?;
            let start = std::time::Instant::now();
            let s = sweep::local::run_local(&plan, path, &exe, jobs, threads, &stop)?;
            println!(
                "sweep: {} finished, {} skipped (done before), {} stopped, {} failed in {:.1} min",
                s.finished,
                s.skipped,
                s.stopped,
                s.failed,
                start.elapsed().as_secs_f64() / 60.0
            );
            if s.failed > 0 {
                anyhow::bail!(
                    "{} run(s) failed: `host-trainer sweep status {}`",
                    s.failed,
                    plan.out.display()
                );
            }
            Ok(())
        }
        Executor::Slurm => {
            let mut settings = plan.slurm.clone();
            let pick = |a: &Option<String>, b: &mut Option<String>| {
                if a.is_some() {
                    b.clone_from(a);
                }
            };
            pick(&args.partition, &mut settings.partition);
            pick(&args.account, &mut settings.account);
            pick(&args.qos, &mut settings.qos);
            pick(&args.time, &mut settings.time);
            pick(&args.mem, &mut settings.mem);
            if args.max_parallel.is_some() {
                settings.max_parallel = args.max_parallel;
            }
            settings.extra.extend(args.sbatch.iter().cloned());
            let Some(job) = sweep::slurm::write_array_job(&plan, &exe, threads, &settings)? else {
                println!("every run of {} is done", path.display());
                return Ok(());
            };
            println!(
                "wrote {} ({} array tasks)",
                job.script.display(),
                job.indices.len()
            );
            if args.no_submit {
                println!(
                    "not submitted (--no-submit): sbatch {}",
                    job.script.display()
                );
            } else {
                let id = sweep::slurm::submit(&job)?;
                println!(
                    "submitted job array {id}; follow it with `host-trainer sweep status {}`",
                    plan.out.display()
                );
            }
            Ok(())
        }
    }
}

fn print_returns(r: &export::ModelReturns, episodes: usize) {
    let ((fm, fs), (qm, qs)) = r.summary();
    println!("f32 actor:         return {fm:.1} ± {fs:.1} over {episodes} episodes");
    println!("fixed-point actor: return {qm:.1} ± {qs:.1} on the same episodes");
    println!(
        "per inference: {:.0} SOPs, firing {:?}, {:.2} nJ (dense ANN of the same shape: {:.2} nJ)",
        r.sops_per_inference,
        r.firing_rates
            .iter()
            .map(|x| (x * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>(),
        r.snn_nj,
        r.ann_nj
    );
}

/// `export --format nir`: from a run (f32 weights unless `--quant`) or a model file (as stored).
fn export_nir(
    run: Option<(&Path, Snapshot)>,
    model: Option<&Path>,
    out: &Path,
    quant: Option<Quant>,
    episodes: usize,
    force: bool,
) -> anyhow::Result<()> {
    let source = match (run, model) {
        (Some((dir, which)), _) => export::NirSource::Run {
            dir,
            which,
            format: quant.map_or(WeightFormat::F32, WeightFormat::from),
            episodes,
        },
        (None, Some(_)) if quant.is_some() => anyhow::bail!(
            "--quant applies to a run; a model file is exported with the weights it stores"
        ),
        (None, Some(path)) => export::NirSource::Model(path),
        (None, None) => anyhow::bail!("give --run or --model"),
    };
    let r = export::export_nir(source, out, force)?;
    println!(
        "wrote {} ({} bytes): NIR graph of {} {} layers, {:?} weights, dt = {} s (docs/nir.md)",
        out.display(),
        r.file_bytes,
        r.layers,
        r.neuron.name(),
        r.weights,
        export::nir::DT
    );
    if let Some(returns) = &r.float_returns {
        let (m, s) = mean_std(returns);
        println!(
            "f32 actor:         return {m:.1} ± {s:.1} over {} episodes",
            returns.len()
        );
    }
    Ok(())
}

/// `eval --model`: the env comes from the model's provenance; a different `--env` is refused.
fn eval_model(
    path: &Path,
    env: Option<&str>,
    allow_mismatch: bool,
    seed: u64,
    episodes: usize,
) -> anyhow::Result<()> {
    let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let buf = snn_core::AlignedBuf::new(&bytes);
    let model = buf
        .model()
        .with_context(|| format!("loading {}", path.display()))?;
    let recorded = model.provenance().map(|p| p.env.to_string());
    let env = match (env, recorded.as_deref()) {
        (Some(given), Some(rec)) if given != rec && !allow_mismatch => anyhow::bail!(
            "{} was trained on {rec}, not {given} (pass --allow-env-mismatch to evaluate it anyway)",
            path.display()
        ),
        (Some(given), _) => given.to_string(),
        (None, Some(rec)) => rec.to_string(),
        (None, None) => anyhow::bail!(
            "{} records no env (a version-1 model file): name it with --env",
            path.display()
        ),
    };
    if let Some(p) = model.provenance() {
        println!(
            "{}: {} on {} from run {} ({} env steps, seed {}, return {:.1} at export; {})",
            path.display(),
            p.method,
            p.env,
            p.run,
            p.steps,
            p.seed,
            p.eval_return,
            p.trainer_version
        );
    }
    let r = export::evaluate_model(&bytes, &env, seed, episodes)?;
    print_returns(&r, episodes);
    Ok(())
}

fn main() -> anyhow::Result<()> {
    // Output piped into `head` and the like: end quietly when the reader goes, as Unix tools do,
    // instead of panicking on a failed print.
    // SAFETY: setting a signal's disposition to the default before any thread is started.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    match Cli::parse().command {
        Some(Command::EnvReplay { env, input }) => env_replay(&env, &input),
        Some(Command::Train(args)) => train(&args),
        Some(Command::Sweep(args)) => sweep_cmd(&args),
        Some(Command::TargetSmoothness {
            run,
            updates,
            states,
            tau,
            eps,
            seed,
            out,
        }) => {
            use host_trainer::smoothness::{self, SmoothnessConfig};
            let cfg = SmoothnessConfig {
                updates,
                states,
                tau,
                eps,
                seed,
                ..Default::default()
            };
            let series = smoothness::measure(&run, &cfg)?;
            println!(
                "{} ({updates} updates, {states} fixed replay states, τ = {tau}, ε = {eps}):",
                run.display()
            );
            println!(
                "| target | jumps > ε per state (per output) | total variation per state | largest jump | final MSE to online |"
            );
            println!("|---|---|---|---|---|");
            let fmt = |v: &[f64]| {
                v.iter()
                    .map(|x| format!("{x:.2}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            for s in &series {
                println!(
                    "| {} | {} | {} | {} | {:.2e} |",
                    s.name,
                    fmt(&s.jumps),
                    fmt(&s.total_variation),
                    fmt(&s.max_jump),
                    s.final_gap
                );
            }
            smoothness::plot(&series, &out)?;
            write_atomic(
                &out.with_extension("csv"),
                smoothness::csv(&series).as_bytes(),
            )?;
            let summary: Vec<serde_json::Value> = series
                .iter()
                .map(|s| {
                    serde_json::json!({
                        "target": s.name, "jumps": s.jumps, "total_variation": s.total_variation,
                        "max_jump": s.max_jump, "final_gap": s.final_gap,
                    })
                })
                .collect();
            write_atomic(
                &out.with_extension("json"),
                (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
            )?;
            println!("wrote {} (and .svg, .csv, .json)", out.display());
            Ok(())
        }
        Some(Command::Table {
            runs,
            baseline,
            format,
            resamples,
            energy,
            episodes,
            pj_per_sop,
            pj_per_mac,
        }) => {
            if energy {
                let model = snn_core::EnergyModel {
                    pj_per_sop,
                    pj_per_mac,
                };
                let t = host_trainer::table::energy_table(&runs, &model, episodes)?;
                match format {
                    TableFormat::Json => println!("{}", serde_json::to_string_pretty(&t)?),
                    _ => print!("{}", t.markdown()),
                }
                return Ok(());
            }
            let base = host_trainer::method::Method::from_name(&baseline)
                .with_context(|| format!("unknown baseline method {baseline:?}"))?;
            let boot = host_trainer::stats::BootstrapConfig {
                resamples,
                ..Default::default()
            };
            let t = host_trainer::table::table(&runs, base, &boot)?;
            match format {
                TableFormat::Md => print!("{}", t.markdown()),
                TableFormat::Csv => print!("{}", t.csv()),
                TableFormat::Json => println!("{}", serde_json::to_string_pretty(&t)?),
            }
            Ok(())
        }
        Some(Command::Eval {
            run,
            best,
            model,
            env,
            allow_env_mismatch,
            seed,
            episodes,
        }) => match (run, model) {
            (Some(run), _) => {
                let (returns, lens) = evaluate_run(&run, Snapshot::from_best(best), episodes)?;
                let (m, sd) = mean_std(&returns);
                let mean_len = lens.iter().sum::<usize>() as f64 / lens.len().max(1) as f64;
                println!(
                    "{}: return {m:.1} ± {sd:.1} over {episodes} episodes (mean length {mean_len:.0})",
                    run.display()
                );
                println!("returns: {returns:?}");
                Ok(())
            }
            (None, Some(model)) => {
                eval_model(&model, env.as_deref(), allow_env_mismatch, seed, episodes)
            }
            (None, None) => unreachable!("clap requires --run or --model"),
        },
        Some(Command::Plot { runs, out, metric }) => {
            for c in host_trainer::plot::plot(&runs, &out, metric.as_deref())? {
                let best = c
                    .points
                    .iter()
                    .map(|p| p.1)
                    .fold(f64::NEG_INFINITY, f64::max);
                let what = metric
                    .as_deref()
                    .map_or("best mean return".into(), |m| format!("largest mean {m}"));
                println!(
                    "{} {}: {} run(s), {} points, {what} {best:.4}",
                    c.env,
                    c.method,
                    c.runs,
                    c.points.len()
                );
            }
            println!(
                "wrote {} and {}",
                out.display(),
                out.with_extension("svg").display()
            );
            Ok(())
        }
        Some(Command::Export {
            run,
            best,
            model,
            out,
            format: ExportFormat::Nir,
            quant,
            episodes,
            force,
        }) => export_nir(
            run.as_deref().map(|r| (r, Snapshot::from_best(best))),
            model.as_deref(),
            &out,
            quant,
            episodes,
            force,
        ),
        Some(Command::Export {
            run,
            best,
            out,
            quant,
            episodes,
            force,
            ..
        }) => {
            let run =
                run.context("--model converts a model file to a NIR graph: add --format nir")?;
            let quant = quant.unwrap_or(Quant::I16);
            let format = WeightFormat::from(quant);
            let r = export::export(
                &run,
                Snapshot::from_best(best),
                &out,
                format,
                episodes,
                force,
            )?;
            println!(
                "wrote {} ({} bytes, {quant:?} weights; {} {} after {} env steps)",
                out.display(),
                r.file_bytes,
                r.method,
                r.env,
                r.steps
            );
            if r.collapsed_encoder_widths > 0 {
                println!(
                    "{} encoder widths had collapsed below {:e}: exported at it (the returns \
                     below are the exported file's)",
                    r.collapsed_encoder_widths,
                    host_trainer::spiking::EXPORTED_MIN_ENC_SIGMA
                );
            }
            print_returns(&r.returns, episodes);
            write_json_report(&out.with_extension("json"), &r)
        }
        // The main job: the default training run.
        None => train(&TrainArgs::default()),
    }
}
