//! `firmware-sim`: hardware-in-the-loop tools for the exported spiking actor.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use firmware_sim::bench::{self, HIDDEN};
use firmware_sim::qemu::{QemuConfig, QemuLink};
use firmware_sim::report::{
    self, Backend, DEFAULT_ACT_BITS, DEFAULT_OBS_BITS, FootprintReport, RunOptions, SerialOptions,
};
use firmware_sim::robustness;
use hil_link::Quant;
use loop_conditions::FaultConfig;
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Parser)]
#[command(about = "Hardware-in-the-loop simulation of the exported spiking actor")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Instructions per inference on QEMU Cortex-M4 and the firmware's footprint.
    Bench {
        /// Observations per configuration.
        #[arg(long, default_value_t = 20)]
        samples: usize,
        /// Seed of the random models and observations.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Architecture of the random models.
        #[arg(long, value_enum, default_value_t = bench::Arch::PtLif)]
        arch: bench::Arch,
    },
    /// Runs the exported actor in a hardware-in-the-loop loop with the MuJoCo task.
    ///
    /// Episode e starts from env.reset(Some(seed + e)); the float actor (same model file,
    /// unquantised observations, no faults) runs on the same seeds for comparison.
    Run(RunArgs),
    /// Prints the .text/.rodata/.data/.bss sizes of a firmware ELF.
    Footprint {
        /// The ELF (default: the one ./scripts/setup.sh builds).
        #[arg(long)]
        elf: Option<PathBuf>,
        /// Also run it under QEMU and measure its peak stack (RAM = .data + .bss + stack).
        #[arg(long)]
        stack: bool,
    },
    /// The deployed actor's return over a grid of loop conditions, relative to the float actor's
    /// ideal-loop return on the same seeds: OUT.json and a heatmap OUT.png.
    ///
    /// Each axis takes a comma-separated list; the grid is their product.
    Robustness(RobustnessArgs),
    /// Writes a random Hopper- or Ant-shaped model (the bench's), e.g. to embed with SNN_MODEL.
    RandomModel {
        /// Task shape.
        #[arg(long, value_enum)]
        shape: ShapeArg,
        /// Weight format.
        #[arg(long, value_enum, default_value_t = Quant::I16)]
        weights: Quant,
        /// Seed (the bench's default is 7).
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Architecture.
        #[arg(long, value_enum, default_value_t = bench::Arch::PtLif)]
        arch: bench::Arch,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
}

/// What every HIL command runs: a model on a task, a backend, episodes and seeds.
#[derive(clap::Args)]
struct LoopRunArgs {
    /// The exported model (i16 or i8 weights).
    #[arg(long)]
    model: PathBuf,
    /// Gymnasium task id (default: the task the model records; required for models that record
    /// none, e.g. format version 1).
    #[arg(long)]
    env: Option<String>,
    /// Run on --env even if the model records that it was trained on another task.
    #[arg(long)]
    allow_env_mismatch: bool,
    /// Controller backend.
    #[arg(long, value_enum, default_value_t = BackendArg::Host)]
    backend: BackendArg,
    /// Serial device of the `serial` backend (a board's `/dev/ttyACM0`, or a pty).
    #[arg(long, required_if_eq("backend", "serial"))]
    port: Option<PathBuf>,
    /// Baud rate of the `serial` backend (the firmware's UART runs at 115200).
    #[arg(long, default_value_t = firmware_sim::serial::DEFAULT_BAUD)]
    baud: u32,
    /// Longest wait for one reply from a firmware backend, in milliseconds.
    #[arg(long, default_value_t = 5000)]
    timeout_ms: u64,
    /// The QEMU backend's link to the firmware: semihosting FIFOs or the board's UART (a pty).
    #[arg(long, value_enum, default_value_t = QemuLinkArg::Semihosting)]
    qemu_link: QemuLinkArg,
    /// Episodes (per cell for `robustness`).
    #[arg(long, default_value_t = 5)]
    episodes: usize,
    /// Base seed: episode e uses seed + e.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl LoopRunArgs {
    /// The run options of these arguments with firmware-sim's default converters and no faults.
    fn options(&self) -> Result<RunOptions> {
        let backend = match self.backend {
            BackendArg::Host => Backend::Host,
            BackendArg::Qemu => Backend::Qemu,
            BackendArg::Serial => Backend::Serial,
        };
        let timeout = Duration::from_millis(self.timeout_ms);
        let qemu = match (self.backend, self.qemu_link) {
            (BackendArg::Qemu, QemuLinkArg::Uart) => Some(QemuConfig {
                link: QemuLink::Uart,
                timeout,
                ..QemuConfig::locate()?
            }),
            (BackendArg::Qemu, QemuLinkArg::Semihosting) => Some(QemuConfig {
                timeout,
                ..QemuConfig::locate()?
            }),
            _ => None,
        };
        let serial = self.port.as_ref().map(|port| SerialOptions {
            port: port.clone(),
            baud: self.baud,
            timeout,
        });
        Ok(RunOptions {
            episodes: self.episodes,
            seed: self.seed,
            env: self.env.clone(),
            allow_env_mismatch: self.allow_env_mismatch,
            qemu,
            serial,
            ..RunOptions::new(&self.model, backend)
        })
    }
}

#[derive(clap::Args)]
struct RunArgs {
    #[command(flatten)]
    common: LoopRunArgs,
    /// ADC resolution in bits, 1..=16; 0 sends unquantised Q15.16 observations.
    #[arg(long, default_value_t = DEFAULT_OBS_BITS)]
    obs_bits: u8,
    /// ADC full scale (±): one value for every channel or one per channel, comma-separated
    /// (default: ±1 for IDP's position/sin/cos channels, ±10 for velocities and forces).
    #[arg(long, value_delimiter = ',')]
    obs_range: Option<Vec<f64>>,
    /// PWM resolution in bits (signed, 2..=16); 0 applies the Q15.16 action as it is.
    #[arg(long, default_value_t = DEFAULT_ACT_BITS)]
    act_bits: u8,
    /// Control periods between an observation and the application of its command.
    #[arg(long, default_value_t = 0)]
    latency: usize,
    /// Probability that a sensor frame is lost.
    #[arg(long, default_value_t = 0.0)]
    drop_rate: f64,
    /// Probability that a sensor frame has one byte flipped on the wire.
    #[arg(long, default_value_t = 0.0)]
    corrupt_rate: f64,
    /// Standard deviation of Gaussian sensor noise, in observation units.
    #[arg(long, alias = "obs-noise", default_value_t = 0.0)]
    noise: f64,
    /// Also write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(clap::Args)]
struct RobustnessArgs {
    #[command(flatten)]
    common: LoopRunArgs,
    /// Actuation latencies, control periods.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    latency: Vec<usize>,
    /// Probabilities of a lost sensor frame.
    #[arg(long, value_delimiter = ',', default_value = "0,0.05,0.1,0.2")]
    drop_rate: Vec<f64>,
    /// Probabilities of a corrupted sensor frame.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    corrupt_rate: Vec<f64>,
    /// Sensor noise standard deviations (observation units).
    #[arg(long, alias = "obs-noise", value_delimiter = ',', default_value = "0")]
    noise: Vec<f64>,
    /// ADC resolutions in bits (0: unquantised).
    #[arg(long, value_delimiter = ',', default_value = "12")]
    obs_bits: Vec<u8>,
    /// PWM resolutions in bits (0: unquantised).
    #[arg(long, value_delimiter = ',', default_value = "12")]
    act_bits: Vec<u8>,
    /// ADC full scale (±): one value or one per channel (default: firmware-sim run's).
    #[arg(long, value_delimiter = ',')]
    obs_range: Option<Vec<f64>>,
    /// Return the cells are relative to (default: the float actor's ideal-loop return on the
    /// same seeds), e.g. the nominal actor's, to put several actors' reports on one scale.
    #[arg(long)]
    reference: Option<f64>,
    /// Output prefix: writes OUT.json and OUT.png.
    #[arg(long)]
    out: PathBuf,
    /// Replace existing OUT.json / OUT.png.
    #[arg(long)]
    force: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Host,
    Qemu,
    Serial,
}

#[derive(Clone, Copy, ValueEnum)]
enum QemuLinkArg {
    Semihosting,
    Uart,
}

#[derive(Clone, Copy, ValueEnum)]
enum ShapeArg {
    Hopper,
    Ant,
}

fn run(args: RunArgs) -> Result<()> {
    let opts = RunOptions {
        obs_bits: (args.obs_bits != 0).then_some(args.obs_bits),
        obs_range: args.obs_range,
        act_bits: (args.act_bits != 0).then_some(args.act_bits),
        latency: args.latency,
        faults: FaultConfig {
            noise: args.noise,
            drop_rate: args.drop_rate,
            corrupt_rate: args.corrupt_rate,
        },
        ..args.common.options()?
    };
    // Episodes can take minutes under QEMU: one line per finished episode, on stderr so that
    // stdout keeps only the report.
    let episodes = opts.episodes;
    let r = report::run_with_progress(&opts, |e, row| {
        eprintln!(
            "episode {}/{episodes} (seed {}): HIL return {:.1} in {} steps, float return {:.1} in {} steps",
            e + 1,
            row.seed,
            row.hil_return,
            row.hil_steps,
            row.float_return,
            row.float_steps
        );
    })?;
    let bits = |b: Option<u8>| b.map_or("unquantised".to_owned(), |b| format!("{b} bit"));
    let s = &r.settings;
    println!(
        "{} on {} ({:?} backend): ADC {} over ±{:?}, PWM {}, latency {}, noise {}, drop {}, corrupt {}",
        r.model.display(),
        r.env,
        r.backend,
        bits(s.obs_bits),
        s.obs_range,
        bits(s.act_bits),
        s.latency,
        s.faults.noise,
        s.faults.drop_rate,
        s.faults.corrupt_rate
    );
    match &r.provenance {
        Some(p) => println!(
            "trained: {} on {}, run {}, {} steps, seed {}, eval return {:.1} ({})",
            p.method, p.env, p.run, p.steps, p.seed, p.eval_return, p.trainer_version
        ),
        None => println!("trained: no provenance recorded in the model"),
    }
    println!("| seed | HIL return | steps | float return | steps | dropped | rejected |");
    println!("|---|---|---|---|---|---|---|");
    for e in &r.episodes {
        println!(
            "| {} | {:.1} | {} | {:.1} | {} | {} | {} |",
            e.seed, e.hil_return, e.hil_steps, e.float_return, e.float_steps, e.dropped, e.rejected
        );
    }
    println!(
        "mean: HIL {:.1}, float {:.1} ({:+.2} %)",
        r.hil_mean,
        r.float_mean,
        100.0 * r.relative_difference
    );
    let p = &r.per_inference;
    match (p.instructions, p.host_ns) {
        (Some(i), _) => println!(
            "per inference: {i:.0} guest instructions (max {})",
            p.max_instructions.unwrap_or(0)
        ),
        (_, Some(ns)) => println!("per inference: {:.1} µs host time", ns / 1000.0),
        _ => {}
    }
    if let (Some(t), Some(c)) = (p.core_ticks, p.clock) {
        println!(
            "per inference: {t:.0} core-clock ticks ({:?}, max {}), {:.1} µs at {} Hz",
            c.tick_source,
            p.max_core_ticks.unwrap_or(0),
            c.mean_us,
            c.core_hz
        );
    }
    println!(
        "per inference: spikes {:?}, {:.0} SOPs, {:.2} nJ (dense ANN of the same shape {:.2} nJ)",
        p.spikes
            .iter()
            .map(|s| s.round() as u64)
            .collect::<Vec<_>>(),
        p.sops,
        p.snn_nj,
        p.ann_nj
    );
    println!(
        "link: {:.1} B/step to the controller, {:.1} B/step back; {} frames dropped, {} rejected",
        r.link.tx_bytes_per_step,
        r.link.rx_bytes_per_step,
        r.link.frames_dropped,
        r.link.frames_rejected
    );
    match &r.footprint {
        Some(f) => println!("{f}"),
        None => println!("firmware footprint: no ELF built (run ./scripts/setup.sh)"),
    }
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&r)?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
        println!("report in {}", path.display());
    }
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file in the same folder, so a reader never sees
/// half a file.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))
}

fn robustness(args: RobustnessArgs) -> Result<()> {
    let json = args.out.with_extension("json");
    let png = args.out.with_extension("png");
    for p in [&json, &png] {
        if p.exists() && !args.force {
            anyhow::bail!(
                "{} exists; choose another --out or pass --force to replace it",
                p.display()
            );
        }
    }
    let axes = robustness::Axes {
        latency: args.latency,
        drop_rate: args.drop_rate,
        corrupt_rate: args.corrupt_rate,
        noise: args.noise,
        obs_bits: args.obs_bits,
        act_bits: args.act_bits,
    };
    let opts = RunOptions {
        obs_range: args.obs_range,
        ..args.common.options()?
    };
    let reference = args.reference.map_or(
        robustness::Reference::FloatIdealLoop,
        robustness::Reference::Given,
    );
    let r = robustness::run(&opts, &axes, reference, |i, n, c| {
        eprintln!(
            "cell {}/{n}: latency {}, drop {}, corrupt {}, noise {}, ADC {}, PWM {}: return {:.1} ({:.1} %)",
            i + 1,
            c.cell.latency,
            c.cell.drop_rate,
            c.cell.corrupt_rate,
            c.cell.noise,
            c.cell.obs_bits,
            c.cell.act_bits,
            c.mean,
            100.0 * c.relative
        );
    })?;
    if let Some(dir) = json.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_atomic(&json, serde_json::to_string_pretty(&r)?.as_bytes())?;
    // The image encoder goes by the extension, so the temporary file ends in .png too.
    let tmp_png = png.with_extension("tmp.png");
    firmware_sim::heatmap::draw(&r, &tmp_png)?;
    std::fs::rename(&tmp_png, &png).with_context(|| format!("renaming to {}", png.display()))?;
    let (rows, cols, col_name, values) = r.table();
    println!(
        "{} on {} ({:?}, {} episodes per cell): float ideal-loop return {:.1}; return relative to {:.1}",
        r.model.display(),
        r.env,
        r.backend,
        r.episodes,
        r.float_nominal,
        r.reference
    );
    println!(
        "| | {} |",
        cols.iter()
            .map(|c| format!("{col_name} {c}"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("|---|{}", "---|".repeat(cols.len()));
    for (row, vals) in rows.iter().zip(&values) {
        println!(
            "| {row} | {} |",
            vals.iter()
                .map(|v| format!("{:.1} %", 100.0 * v))
                .collect::<Vec<_>>()
                .join(" | ")
        );
    }
    println!("report in {} and {}", json.display(), png.display());
    Ok(())
}

fn main() -> Result<()> {
    // Output piped into `head` and the like: end quietly when the reader goes, as Unix tools do,
    // instead of panicking on a failed print.
    // SAFETY: setting a signal's disposition to the default before any thread is started.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    match Cli::parse().command {
        Cmd::Run(args) => run(args)?,
        Cmd::Robustness(args) => robustness(args)?,
        Cmd::Bench {
            samples,
            seed,
            arch,
        } => {
            let config = QemuConfig::locate()?;
            let rows = bench::run(&config, samples, seed, arch)?;
            println!(
                "QEMU mps2-an386 Cortex-M4F, -icount shift=0 (SysTick × 40 = guest instructions), \
                 {arch:?}, T = 5, hidden {HIDDEN:?}, {samples} random observations per row; \
                 every result equal to the host fixed-point path bit for bit.\n"
            );
            println!(
                "| shape (obs, act) | weights | model bytes | kernel | insns/inference (median) | min–max | layer firing | SOPs | MACs |"
            );
            println!("|---|---|---|---|---|---|---|---|---|");
            for r in &rows {
                println!(
                    "| {} ({}, {}) | {:?} | {} | {:?} | {} | {}–{} | {:.1} % | {} | {} |",
                    r.shape.name,
                    r.shape.obs,
                    r.shape.act,
                    r.format,
                    r.model_bytes,
                    r.kernel,
                    r.median_insns,
                    r.range.0,
                    r.range.1,
                    100.0 * r.firing,
                    r.sops,
                    r.macs
                );
            }
            println!();
            println!("{}", FootprintReport::read(config.elf)?);
        }
        Cmd::Footprint { elf, stack } => {
            let config = match elf {
                Some(e) => QemuConfig::for_elf(e)?,
                None => QemuConfig::locate()?,
            };
            let f = FootprintReport::read(config.elf.clone())?;
            println!("{f}");
            if stack {
                let peak = firmware_sim::footprint::peak_stack(&config)?;
                println!(
                    "peak stack {peak} B (painted, every request kind), RAM {} B",
                    f.ram + peak
                );
            }
        }
        Cmd::RandomModel {
            shape,
            weights,
            seed,
            arch,
            out,
        } => {
            let shape = match shape {
                ShapeArg::Hopper => bench::HOPPER,
                ShapeArg::Ant => bench::ANT,
            };
            let bytes = bench::random_spec_of(seed, shape, arch).to_bytes(weights.into())?;
            std::fs::write(&out, &bytes)?;
            println!("{}: {} bytes", out.display(), bytes.len());
        }
    }
    Ok(())
}
