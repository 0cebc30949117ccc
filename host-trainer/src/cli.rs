//! Command-line definitions of the `host-trainer` binary; one variant per subcommand.

use std::path::PathBuf;

use clap::builder::PossibleValuesParser;
use clap::{Args, Parser, Subcommand};
use hil_link::Quant;
use host_trainer::config::{ActorKind, TargetKind};
use host_trainer::spiking::{IntraConnections, ResetGrad};
use host_trainer::td3::ProxyLoss;

/// Training of spiking actors with TD3 on the Gymnasium MuJoCo v4 tasks.
#[derive(Debug, Parser)]
#[command(name = "host-trainer", version, about)]
pub struct Cli {
    /// The subcommand; without one, the default `train` runs (PT-LIF on InvertedDoublePendulum-v4).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train an actor with TD3 (Polyak target) or the proxy target.
    ///
    /// Without flags: PT-LIF on InvertedDoublePendulum-v4, seed 0, 30k training steps after
    /// 1000 random ones, into runs/pt-lif-inverteddoublependulum-s0-HASH (HASH: of the resolved
    /// configuration, so different runs never share a default folder). Defaults otherwise follow
    /// the paper per neuron kind (Tables 5-7); `--config FILE.toml` and every flag override them.
    /// A folder that is not empty is refused: continue its run with `--resume`, or `--force`.
    Train(Box<TrainArgs>),
    /// Evaluate a run's actor (deterministic episodes on a fresh env seeded seed+100), or a model
    /// file's f32 and fixed-point actors on the task it records.
    Eval {
        /// Run folder (with checkpoint.bin).
        #[arg(long, required_unless_present = "model", conflicts_with = "model")]
        run: Option<PathBuf>,
        /// The run's best-evaluated actor (best-actor.bin) instead of its last checkpoint's.
        #[arg(long, requires = "run")]
        best: bool,
        /// Exported model file; evaluated on the env it records (or `--env` for older files).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Env for `--model`; must equal the one the model records, unless --allow-env-mismatch.
        #[arg(long, requires = "model")]
        env: Option<String>,
        /// Evaluate a model on another env than the one it records (same dimensions only).
        #[arg(long, requires = "env")]
        allow_env_mismatch: bool,
        /// Base seed of the episodes for `--model` (the env is seeded once with it).
        #[arg(long, default_value_t = 100, requires = "model")]
        seed: u64,
        /// Episodes.
        #[arg(long, default_value_t = 10)]
        episodes: usize,
    },
    /// Plot learning curves (mean and std band over seeds of runs sharing env and method).
    Plot {
        /// Run folders.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// PNG to write; an SVG is written next to it.
        #[arg(long, default_value = "curves.png")]
        out: PathBuf,
        /// Plot this column of metrics.csv instead of the return, e.g. target_gap (Fig. 2(d)).
        #[arg(long)]
        metric: Option<String>,
    },
    /// Export a run's spiking actor to a model file for snn-core and firmware, or to a NIR graph.
    ///
    /// Reports the f32 and the fixed-point actor's returns on the same episodes and the energy
    /// per inference from the measured spikes (77 fJ/SOP, 3.97 pJ/MAC for the ANN of the same shape).
    /// `--format nir` writes the actor as a NIR graph (HDF5, the `nir` package's layout) for
    /// snnTorch, Norse, Lava and the other NIR frameworks, from a run or a model file (docs/nir.md).
    Export {
        /// Run folder (with checkpoint.bin).
        #[arg(long, required_unless_present = "model", conflicts_with = "model")]
        run: Option<PathBuf>,
        /// The run's best-evaluated actor (best-actor.bin) instead of its last checkpoint's.
        #[arg(long, requires = "run")]
        best: bool,
        /// With --format nir: an exported model file to convert instead of a run, as stored.
        #[arg(long)]
        model: Option<PathBuf>,
        /// File to write, e.g. models/pt-lif-idp.snn (or .nir with --format nir).
        #[arg(long)]
        out: PathBuf,
        /// What to write: snn-core's model file, or a NIR graph.
        #[arg(long, value_enum, default_value_t = ExportFormat::Snn)]
        format: ExportFormat,
        /// Weight storage [default: i16]; a NIR graph carries the f32 trained weights unless
        /// this is given (then the quantised ones, dequantised).
        #[arg(long, value_enum)]
        quant: Option<Quant>,
        /// Evaluation episodes per path (for a NIR graph, of the f32 actor it describes).
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Replace an existing file at --out.
        #[arg(long)]
        force: bool,
    },
    /// Run a sweep plan (tasks × methods × seeds) here or on a Slurm cluster, or show its state.
    ///
    /// Idempotent: finished runs are skipped and interrupted ones resume from their checkpoint,
    /// so the same command after a crash, a Ctrl-C or a reboot completes what is missing.
    #[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
    Sweep(Box<SweepArgs>),
    /// The paper's Table 1 from run folders (or folders of runs, e.g. a sweep's output).
    ///
    /// Per task × method the max average return, mean ± std over seeds; APG against the
    /// baseline; IQM of normalised scores and the probability of improvement over the baseline
    /// with stratified-bootstrap 95 % intervals (the definitions are printed with the table).
    Table {
        /// Run folders or folders of runs.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Baseline method for APG, normalisation and the probability of improvement.
        #[arg(long, default_value = "td3")]
        baseline: String,
        /// Output format.
        #[arg(long, value_enum, default_value_t = TableFormat::Md)]
        format: TableFormat,
        /// Bootstrap resamples (rliable's default is 50,000).
        #[arg(long, default_value_t = 50_000)]
        resamples: usize,
        /// Table 2 instead: energy per inference from each actor's measured synaptic operations.
        #[arg(long)]
        energy: bool,
        /// Table 2: evaluation episodes per run that measure the synaptic operations.
        #[arg(long, default_value_t = 3)]
        episodes: usize,
        /// Table 2: pJ per synaptic operation (the paper's 77 fJ).
        #[arg(long, default_value_t = 0.077)]
        pj_per_sop: f64,
        /// Table 2: pJ per multiply-accumulate (3.97; the paper's Table 2 used 12.5 per FLOP).
        #[arg(long, default_value_t = 3.97)]
        pj_per_mac: f64,
    },
    /// The paper's Fig. 2(a)-(c): how smoothly a Polyak spiking target, a Polyak ANN target and the
    /// proxy follow a run's frozen spiking actor (jumps > ε and total variation per output).
    TargetSmoothness {
        /// Run folder of a trained spiking actor (with checkpoint.bin).
        #[arg(long)]
        run: PathBuf,
        /// Target updates.
        #[arg(long, default_value_t = 3000)]
        updates: usize,
        /// Fixed replay states the outputs are logged on.
        #[arg(long, default_value_t = 256)]
        states: usize,
        /// Polyak rate of the spiking and ANN targets.
        #[arg(long, default_value_t = 0.005)]
        tau: f32,
        /// A change of a normalised output above this between two updates counts as a jump.
        #[arg(long, default_value_t = 0.05)]
        eps: f32,
        /// Seed of the fresh targets and of the state sample.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Figure to write (PNG; an SVG, a CSV of the trajectories and a JSON summary beside it).
        #[arg(long, default_value = "target-smoothness.png")]
        out: PathBuf,
    },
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

/// What `export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// snn-core's model file (docs/model-format.md), for firmware and `eval --model`.
    Snn,
    /// A NIR graph in HDF5 (docs/nir.md), for other SNN frameworks.
    Nir,
}

/// Output format of `table`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TableFormat {
    /// Markdown, the paper's layout.
    Md,
    /// One row per task and method.
    Csv,
    /// Everything, machine-readable.
    Json,
}

/// Where a sweep's runs execute.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Executor {
    /// Child processes on this machine.
    Local,
    /// One Slurm job array.
    Slurm,
}

/// `sweep PLAN [flags]`, or one of its subcommands.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// A subcommand instead of running a plan.
    #[command(subcommand)]
    pub action: Option<SweepAction>,
    /// The plan (TOML), e.g. plans/paper-table1.toml.
    #[arg(required = true)]
    pub plan: Option<PathBuf>,
    /// List the runs with their state and commands; run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Where the runs execute.
    #[arg(long, value_enum, default_value_t = Executor::Local)]
    pub executor: Executor,
    /// Runs at once (local; default: cores / threads-per-run).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Threads per run (Slurm: cpus-per-task).
    #[arg(long, default_value_t = 1)]
    pub threads_per_run: usize,
    /// Slurm: write the job-array script but do not submit it.
    #[arg(long)]
    pub no_submit: bool,
    /// Slurm partition (overrides the plan's).
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm account.
    #[arg(long)]
    pub account: Option<String>,
    /// Slurm QOS.
    #[arg(long)]
    pub qos: Option<String>,
    /// Slurm time limit per array task, e.g. 48:00:00.
    #[arg(long)]
    pub time: Option<String>,
    /// Slurm memory per array task, e.g. 8G.
    #[arg(long)]
    pub mem: Option<String>,
    /// Slurm array tasks running at once.
    #[arg(long)]
    pub max_parallel: Option<usize>,
    /// Extra `#SBATCH` line, e.g. --sbatch=--constraint=avx2 (repeatable).
    #[arg(long = "sbatch", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
}

/// Subcommands of `sweep`.
#[derive(Debug, Subcommand)]
pub enum SweepAction {
    /// A table of a sweep folder's runs: pending, running, interrupted, failed, done; step; best return.
    Status {
        /// The sweep's output folder.
        dir: PathBuf,
    },
    /// Run (or resume) one run of a plan; what the executors start (exit 75: checkpointed on a signal).
    #[command(hide = true)]
    RunOne {
        /// The plan.
        plan: PathBuf,
        /// The run's position in the plan.
        #[arg(long)]
        index: usize,
        /// Threads for the run.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Refuse to run if the plan file's hash is not this (the plan changed since submission).
        #[arg(long)]
        plan_hash: Option<String>,
    },
}

/// Flags of `train`; each given one overrides the configuration file and the defaults.
#[derive(Debug, Args, Default)]
pub struct TrainArgs {
    /// Continue the run in this folder from its last checkpoint, with its stored configuration
    /// (only `--threads` and `--steps` may be given with it).
    #[arg(long, conflicts_with = "config")]
    pub resume: Option<PathBuf>,
    /// TOML file with any configuration keys (as written to a run folder's config.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// No progress bar: one status line per evaluation instead (for logs and batch jobs).
    #[arg(long)]
    pub no_progress: bool,
    /// Start in a folder that is not empty, replacing the run files in it (config.toml,
    /// evals.csv, metrics.csv, checkpoint.bin).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Gymnasium task id.
    #[arg(long)]
    pub env: Option<String>,
    /// Actor network.
    #[arg(long, value_enum)]
    pub actor: Option<ActorKind>,
    /// Target policy for the critic.
    #[arg(long, value_enum)]
    pub target: Option<TargetKind>,
    /// Seed of everything random in the run.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Training steps after the start steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Steps with uniformly random actions first.
    #[arg(long)]
    pub start_steps: Option<u64>,
    /// Run folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Evaluate every N env steps.
    #[arg(long)]
    pub eval_every: Option<u64>,
    /// Episodes per evaluation.
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Exploration noise (fraction of the action half-range).
    #[arg(long)]
    pub expl_noise: Option<f32>,
    /// Replay capacity.
    #[arg(long)]
    pub replay_size: Option<usize>,
    /// Discount.
    #[arg(long)]
    pub gamma: Option<f32>,
    /// Polyak rate of the target critics (and actor).
    #[arg(long)]
    pub tau: Option<f32>,
    /// Target smoothing noise.
    #[arg(long)]
    pub policy_noise: Option<f32>,
    /// Clip of the target smoothing noise.
    #[arg(long)]
    pub noise_clip: Option<f32>,
    /// Actor update delay d.
    #[arg(long)]
    pub policy_freq: Option<u64>,
    /// Minibatch size.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Actor learning rate.
    #[arg(long)]
    pub actor_lr: Option<f32>,
    /// Critic learning rate.
    #[arg(long)]
    pub critic_lr: Option<f32>,
    /// Proxy learning rate.
    #[arg(long)]
    pub proxy_lr: Option<f32>,
    /// Proxy Adam steps per training step (K).
    #[arg(long)]
    pub proxy_iters: Option<usize>,
    /// Proxy hidden widths, e.g. 800,600.
    #[arg(long, value_delimiter = ',')]
    pub proxy_hidden: Option<Vec<usize>>,
    /// Proxy loss: `mean` (authors' code) or `sum-over-actions` (paper Eq. 8).
    #[arg(long, value_enum)]
    pub proxy_loss: Option<ProxyLoss>,
    /// Critic hidden widths.
    #[arg(long, value_delimiter = ',')]
    pub critic_hidden: Option<Vec<usize>>,
    /// ANN actor hidden widths.
    #[arg(long, value_delimiter = ',')]
    pub ann_hidden: Option<Vec<usize>>,
    /// Spiking actor hidden widths.
    #[arg(long, value_delimiter = ',')]
    pub snn_hidden: Option<Vec<usize>>,
    /// Spiking timesteps T.
    #[arg(long)]
    pub timesteps: Option<usize>,
    /// Encoder neurons per observation dimension.
    #[arg(long)]
    pub enc_pop: Option<usize>,
    /// Output neurons per action dimension.
    #[arg(long)]
    pub dec_pop: Option<usize>,
    /// DN θu sign: `plus` (authors' code) or `minus` (paper).
    #[arg(long, value_parser = PossibleValuesParser::new(["plus", "minus"]))]
    pub dn_theta_u_sign: Option<String>,
    /// Reset-path gradient: `through` (autograd, default) or `detached`.
    #[arg(long, value_enum)]
    pub reset_grad: Option<ResetGrad>,
    /// First-layer input: `spike` (population spikes) or `current` (MDC-SAN: the stimulations).
    #[arg(long, value_parser = PossibleValuesParser::new(["spike", "current"]))]
    pub encoder: Option<String>,
    /// Action readout: `rate` (firing rates), `last-mem` (ILC-SAN), `mean-mem` or `max-mem`.
    #[arg(long, value_parser = PossibleValuesParser::new(["rate", "last-mem", "mean-mem", "max-mem"]))]
    pub decoder: Option<String>,
    /// Leak of the membrane decoder's integrator (1: none).
    #[arg(long)]
    pub mem_decay: Option<f32>,
    /// Intra-layer connections of the output population (ILC-SAN: `full`) or an ablation.
    #[arg(long, value_enum)]
    pub intra: Option<IntraConnections>,
    /// Training settings: `pt` (the PT framework's, default) or `published` (the PopSAN TD3 code's,
    /// which pop-SAN, MDC-SAN and ILC-SAN used: actor lr 1e-4, critic lr 1e-3, batch 100); the
    /// flags above override either.
    #[arg(long, value_enum)]
    pub recipe: Option<Recipe>,
    /// Train in a named set of loop conditions: `mcu` (12-bit ADC and PWM), `latency1` (and one
    /// period of latency), `drops` (and 10 % lost frames), `faults` (latency 1, 5 % lost, 5 %
    /// corrupted frames, noise 0.01); the flags below override it.
    #[arg(long = "loop", value_parser = PossibleValuesParser::new(["mcu", "latency1", "drops", "faults"]))]
    pub loop_profile: Option<String>,
    /// Actuation latency in control periods; the actor keeps that many past commands as input
    /// (at most snn_core::MAX_HISTORY).
    #[arg(long)]
    pub latency: Option<usize>,
    /// Draw each episode's latency from LATENCY_MIN..=LATENCY (domain randomisation).
    #[arg(long)]
    pub latency_min: Option<usize>,
    /// ADC resolution in bits, 1..=16 (0: unquantised).
    #[arg(long)]
    pub obs_bits: Option<u8>,
    /// ADC full scale (±), one value or one per channel (default: firmware-sim's per task).
    #[arg(long, value_delimiter = ',')]
    pub obs_range: Option<Vec<f64>>,
    /// PWM resolution in bits, 2..=16 (0: unquantised).
    #[arg(long)]
    pub act_bits: Option<u8>,
    /// Standard deviation of Gaussian sensor noise (observation units).
    #[arg(long)]
    pub obs_noise: Option<f64>,
    /// Probability that a sensor frame is lost (the plant holds the last command).
    #[arg(long)]
    pub drop_rate: Option<f64>,
    /// Probability that a sensor frame is corrupted (rejected by the controller's CRC).
    #[arg(long)]
    pub corrupt_rate: Option<f64>,
    /// Threads for the updates.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Metrics every N env steps.
    #[arg(long)]
    pub log_every: Option<u64>,
    /// Checkpoint at the first episode end after every N env steps.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
}

impl TrainArgs {
    /// The given flags as configuration keys (enum flags as their TOML spelling).
    pub fn overrides(&self) -> anyhow::Result<toml::Table> {
        let mut t = toml::Table::new();
        let mut td3 = toml::Table::new();
        macro_rules! put {
            ($table:expr, $key:literal, $v:expr) => {
                if let Some(v) = &$v {
                    $table.insert($key.into(), toml::Value::try_from(v)?);
                }
            };
        }
        if self.recipe == Some(Recipe::Published) {
            t.insert("actor_lr".into(), toml::Value::Float(1e-4));
            t.insert("critic_lr".into(), toml::Value::Float(1e-3));
            td3.insert("batch_size".into(), toml::Value::Integer(100));
        }
        put!(t, "env", self.env);
        put!(t, "actor", self.actor);
        put!(t, "target", self.target);
        put!(t, "seed", self.seed);
        put!(t, "steps", self.steps);
        put!(t, "start_steps", self.start_steps);
        put!(t, "out", self.out);
        put!(t, "eval_every", self.eval_every);
        put!(t, "eval_episodes", self.eval_episodes);
        put!(t, "expl_noise", self.expl_noise);
        put!(t, "replay_size", self.replay_size);
        put!(td3, "gamma", self.gamma);
        put!(td3, "tau", self.tau);
        put!(td3, "policy_noise", self.policy_noise);
        put!(td3, "noise_clip", self.noise_clip);
        put!(td3, "policy_freq", self.policy_freq);
        put!(td3, "batch_size", self.batch_size);
        put!(t, "actor_lr", self.actor_lr);
        put!(t, "critic_lr", self.critic_lr);
        put!(t, "proxy_lr", self.proxy_lr);
        put!(t, "proxy_iters", self.proxy_iters);
        put!(t, "proxy_hidden", self.proxy_hidden);
        put!(t, "proxy_loss", self.proxy_loss);
        put!(t, "critic_hidden", self.critic_hidden);
        put!(t, "ann_hidden", self.ann_hidden);
        put!(t, "snn_hidden", self.snn_hidden);
        put!(t, "timesteps", self.timesteps);
        put!(t, "enc_pop", self.enc_pop);
        put!(t, "dec_pop", self.dec_pop);
        put!(
            t,
            "dn_theta_u_sign",
            self.dn_theta_u_sign.as_ref().map(|s| capitalise(s))
        );
        put!(t, "reset_grad", self.reset_grad);
        put!(t, "encoder", self.encoder.as_ref().map(|s| capitalise(s)));
        put!(t, "decoder", self.decoder.as_ref().map(|s| variant_name(s)));
        put!(t, "mem_decay", self.mem_decay);
        put!(t, "intra", self.intra);
        put!(t, "threads", self.threads);
        put!(t, "log_every", self.log_every);
        put!(t, "checkpoint_every", self.checkpoint_every);
        if !td3.is_empty() {
            t.insert("td3".into(), toml::Value::Table(td3));
        }
        let conditions = self.conditions()?;
        if !conditions.is_empty() {
            t.insert("conditions".into(), toml::Value::Table(conditions));
        }
        Ok(t)
    }

    /// The loop-condition flags as the `conditions` table: the profile's values, then the flags.
    fn conditions(&self) -> anyhow::Result<toml::Table> {
        let mut c = match &self.loop_profile {
            Some(name) => toml::Table::try_from(Profile::named(name)?.conditions())?,
            None => toml::Table::new(),
        };
        let mut faults = match c.remove("faults") {
            Some(toml::Value::Table(f)) => f,
            _ => toml::Table::new(),
        };
        macro_rules! put {
            ($table:expr, $key:literal, $v:expr) => {
                if let Some(v) = &$v {
                    $table.insert($key.into(), toml::Value::try_from(v)?);
                }
            };
        }
        put!(c, "latency", self.latency);
        put!(c, "latency_min", self.latency_min);
        put!(c, "obs_range", self.obs_range);
        // 0 bits: no converter, i.e. no key (the profile's may have to go).
        for (key, bits) in [("obs_bits", self.obs_bits), ("act_bits", self.act_bits)] {
            match bits {
                Some(0) => {
                    c.remove(key);
                }
                Some(b) => {
                    c.insert(key.into(), toml::Value::Integer(b.into()));
                }
                None => {}
            }
        }
        put!(faults, "noise", self.obs_noise);
        put!(faults, "drop_rate", self.drop_rate);
        put!(faults, "corrupt_rate", self.corrupt_rate);
        if !faults.is_empty() {
            c.insert("faults".into(), toml::Value::Table(faults));
        }
        Ok(c)
    }
}

use loop_conditions::Profile;

/// A set of training settings, applied before the individual flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Recipe {
    /// The Proxy Target framework's settings (the paper's reruns of every baseline).
    Pt,
    /// The PopSAN TD3 code's optimiser settings, which the baselines' own papers used.
    Published,
}

/// `last-mem` → `LastMem`: snn-core's variant name for a kebab-case flag value.
fn variant_name(s: &str) -> String {
    s.split('-').map(capitalise).collect()
}

/// snn-core's enums serialise by variant name (`Plus`); the flag takes `plus`.
fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}
