//! `firmware-sim run`: HIL episodes next to the float actor's, and what they cost.
//!
//! Seeding: episode `e` of a run with seed `S` starts from `env.reset(Some(S + e))` for both the
//! HIL loop and the float actor, and its faults draw from a ChaCha8 stream seeded with `S + e`,
//! so an episode's result does not depend on how many episodes ran before it.

use crate::controller::Controller;
use crate::footprint::{FootprintError, footprint};
use crate::hil::{Episode, Hil, HilConfig, HilError, InProcessLink, Link};
use crate::host::HostMcu;
use crate::link::FrameLink;
use crate::qemu::{QemuConfig, QemuMcu, guest_instructions};
use crate::serial;
use hil_link::{F32Workspace, Status, TickSource};
use loop_conditions::FaultConfig;
use loop_conditions::{Adc, LoopConditions, Pwm};
use mujoco_tasks::{self as env, Env};
use serde::Serialize;
use snn_core::{ActionHistory, AlignedBuf, Counters, EnergyModel, F32Actor, Model, Provenance};
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Default ADC resolution: a typical microcontroller's 12-bit converter.
pub const DEFAULT_OBS_BITS: u8 = 12;
/// Default PWM resolution: a 16-bit timer run at a 12-bit period.
pub const DEFAULT_ACT_BITS: u8 = 12;

/// Which controller runs the actor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Backend {
    /// snn-core's fixed-point path in this process ([`HostMcu`]).
    Host,
    /// The Cortex-M4F firmware under QEMU ([`QemuMcu`]).
    Qemu,
    /// The firmware behind a serial port: a board, or QEMU's UART as a pty ([`serial::connect`]).
    Serial,
}

/// Where the serial backend finds the firmware.
#[derive(Clone, Debug)]
pub struct SerialOptions {
    /// The device (`/dev/ttyACM0`, a pty).
    pub port: PathBuf,
    /// Its baud rate.
    pub baud: u32,
    /// Longest wait for one reply.
    pub timeout: Duration,
}

/// What `firmware-sim run` was asked to do.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The model file.
    pub model: PathBuf,
    /// Gymnasium task id (`None`: the one the model's provenance records).
    pub env: Option<String>,
    /// Run on `env` even if the model records another task.
    pub allow_env_mismatch: bool,
    /// Controller backend.
    pub backend: Backend,
    /// Episodes.
    pub episodes: usize,
    /// Base seed (episode `e` uses `seed + e`).
    pub seed: u64,
    /// ADC bits (`None`: Q15.16 observations as they are).
    pub obs_bits: Option<u8>,
    /// ADC full scale per observation dimension (`None`: [`default_obs_range`]); one value
    /// applies to every dimension.
    pub obs_range: Option<Vec<f64>>,
    /// PWM bits (`None`: the Q15.16 action as it is).
    pub act_bits: Option<u8>,
    /// Control periods of actuation latency.
    pub latency: usize,
    /// Injected faults.
    pub faults: FaultConfig,
    /// Where the QEMU backend finds QEMU and the firmware (`None`: [`QemuConfig::locate`]).
    pub qemu: Option<QemuConfig>,
    /// Where the serial backend finds the firmware (required for [`Backend::Serial`]).
    pub serial: Option<SerialOptions>,
}

impl RunOptions {
    /// Default quantisation and no faults for `model` on the task it records.
    pub fn new(model: impl Into<PathBuf>, backend: Backend) -> Self {
        RunOptions {
            model: model.into(),
            env: None,
            allow_env_mismatch: false,
            backend,
            episodes: 1,
            seed: 0,
            obs_bits: Some(DEFAULT_OBS_BITS),
            obs_range: None,
            act_bits: Some(DEFAULT_ACT_BITS),
            latency: 0,
            faults: FaultConfig::default(),
            qemu: None,
            serial: None,
        }
    }
}

/// The quantisation, latency and faults a run used.
#[derive(Clone, Debug, Serialize)]
pub struct Settings {
    /// ADC bits (null: unquantised).
    pub obs_bits: Option<u8>,
    /// ADC full scale per dimension.
    pub obs_range: Vec<f64>,
    /// PWM bits (null: unquantised).
    pub act_bits: Option<u8>,
    /// Actuation latency in control periods.
    pub latency: usize,
    /// Injected faults.
    pub faults: FaultConfig,
}

/// One episode of the HIL loop next to the float actor on the same seed.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeRow {
    /// The env seed.
    pub seed: u64,
    /// HIL return.
    pub hil_return: f64,
    /// HIL episode length.
    pub hil_steps: usize,
    /// Float actor's return.
    pub float_return: f64,
    /// Float actor's episode length.
    pub float_steps: usize,
    /// Sensor frames lost.
    pub dropped: u64,
    /// Sensor frames rejected by the controller's checks.
    pub rejected: u64,
}

/// Per-inference activity and cost, averaged over all answered sensor frames.
#[derive(Clone, Debug, Serialize)]
pub struct PerInference {
    /// Inferences measured.
    pub inferences: u64,
    /// Mean guest instructions (QEMU: SysTick ticks × 40); null on the other backends.
    pub instructions: Option<f64>,
    /// Largest guest instruction count; null on the other backends.
    pub max_instructions: Option<u64>,
    /// Mean core-clock ticks the firmware measured (serial backend: a board's cycles).
    pub core_ticks: Option<f64>,
    /// Largest per-inference tick count (serial backend).
    pub max_core_ticks: Option<u64>,
    /// What the ticks count and at what clock (serial backend).
    pub clock: Option<ClockReport>,
    /// Mean wall-clock nanoseconds of the in-process inference; null on the QEMU backend.
    pub host_ns: Option<f64>,
    /// Mean spikes per population (encoder first).
    pub spikes: Vec<f64>,
    /// Mean synaptic operations.
    pub sops: f64,
    /// Estimated energy of the spiking actor (nJ, snn-core's `EnergyModel::PAPER`).
    pub snn_nj: f64,
    /// Estimated energy of a dense ANN of the same shape (nJ).
    pub ann_nj: f64,
}

/// The timer behind a board's tick counts.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ClockReport {
    /// The firmware's timer.
    pub tick_source: TickSource,
    /// The core clock, Hz.
    pub core_hz: u32,
    /// Mean microseconds per inference at that clock.
    pub mean_us: f64,
}

/// Link traffic.
#[derive(Clone, Debug, Serialize)]
pub struct LinkReport {
    /// Request bytes per control step (lost frames included).
    pub tx_bytes_per_step: f64,
    /// Reply bytes per control step.
    pub rx_bytes_per_step: f64,
    /// Sensor frames lost on the wire.
    pub frames_dropped: u64,
    /// Sensor frames rejected by the controller's checks.
    pub frames_rejected: u64,
}

/// Section sizes of the firmware ELF.
#[derive(Clone, Debug, Serialize)]
pub struct FootprintReport {
    /// The ELF.
    pub elf: PathBuf,
    /// `.vector_table` + `.text` bytes.
    pub text: u64,
    /// `.rodata` bytes.
    pub rodata: u64,
    /// `.data` bytes.
    pub data: u64,
    /// `.bss` bytes.
    pub bss: u64,
    /// Flash bytes.
    pub flash: u64,
    /// Static RAM bytes.
    pub ram: u64,
}

impl FootprintReport {
    /// Reads the section sizes of `elf`.
    pub fn read(elf: PathBuf) -> Result<Self, FootprintError> {
        let f = footprint(&elf)?;
        Ok(FootprintReport {
            elf,
            text: f.text,
            rodata: f.rodata,
            data: f.data,
            bss: f.bss,
            flash: f.flash(),
            ram: f.ram(),
        })
    }
}

/// The one-line summary `firmware-sim` prints.
impl fmt::Display for FootprintReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Firmware {}: .text {} B, .rodata {} B, .data {} B, .bss {} B (flash {} B, static RAM {} B)",
            self.elf.display(),
            self.text,
            self.rodata,
            self.data,
            self.bss,
            self.flash,
            self.ram
        )
    }
}

/// The provenance record of the model file (see `snn_core::Provenance`), owned.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProvenanceReport {
    /// Task the actor was trained on.
    pub env: String,
    /// Training method.
    pub method: String,
    /// Training run.
    pub run: String,
    /// The trainer that exported it.
    pub trainer_version: String,
    /// Environment steps of training.
    pub steps: u64,
    /// Training seed.
    pub seed: u64,
    /// Mean evaluation return at export.
    pub eval_return: f32,
}

impl From<Provenance<'_>> for ProvenanceReport {
    fn from(p: Provenance<'_>) -> Self {
        ProvenanceReport {
            env: p.env.to_owned(),
            method: p.method.to_owned(),
            run: p.run.to_owned(),
            trainer_version: p.trainer_version.to_owned(),
            steps: p.steps,
            seed: p.seed,
            eval_return: p.eval_return,
        }
    }
}

/// Everything `firmware-sim run` reports.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    /// The model file.
    pub model: PathBuf,
    /// Where the model came from (null if the file records nothing).
    pub provenance: Option<ProvenanceReport>,
    /// Gymnasium task id the run used.
    pub env: String,
    /// Controller backend.
    pub backend: Backend,
    /// Base seed.
    pub seed: u64,
    /// How episodes are seeded.
    pub seeding: &'static str,
    /// Quantisation, latency, faults.
    pub settings: Settings,
    /// Per-episode returns.
    pub episodes: Vec<EpisodeRow>,
    /// Mean HIL return.
    pub hil_mean: f64,
    /// Mean float-actor return.
    pub float_mean: f64,
    /// (HIL − float) / |float| of the means.
    pub relative_difference: f64,
    /// Per-inference activity and cost.
    pub per_inference: PerInference,
    /// Link traffic.
    pub link: LinkReport,
    /// The firmware's footprint (null if the ELF is not built, host backend only).
    pub footprint: Option<FootprintReport>,
}

/// The model file's bytes, validated.
pub fn read_model(path: &Path) -> Result<AlignedBuf, HilError> {
    let bytes = std::fs::read(path).map_err(|source| HilError::ReadModel {
        path: path.to_owned(),
        source,
    })?;
    let buf = AlignedBuf::new(&bytes);
    parse(&buf, path)?;
    Ok(buf)
}

fn parse<'b>(buf: &'b AlignedBuf, path: &Path) -> Result<Model<'b>, HilError> {
    buf.model().map_err(|source| HilError::Model {
        path: path.to_owned(),
        source,
    })
}

/// The task a run of `model` uses: `requested` if given (refused if the model records another
/// one, unless `allow_mismatch`), else the task the model records.
pub fn resolve_env(
    model: &Path,
    requested: Option<&str>,
    recorded: Option<&str>,
    allow_mismatch: bool,
) -> Result<String, HilError> {
    match (requested, recorded) {
        (Some(r), Some(m)) if r != m && !allow_mismatch => Err(HilError::EnvMismatch {
            model: model.to_owned(),
            requested: r.to_owned(),
            recorded: m.to_owned(),
        }),
        (Some(r), _) | (None, Some(r)) => Ok(r.to_owned()),
        (None, None) => Err(HilError::NoEnv {
            model: model.to_owned(),
        }),
    }
}

/// The ADC full scales of `opts` for `env`'s channels: the task default, one value for all, or
/// one per channel (the rule the trainer's conditions use).
fn obs_range(opts: &RunOptions, env: &dyn Env) -> Result<Vec<f64>, HilError> {
    let conditions = LoopConditions {
        obs_range: opts.obs_range.clone(),
        ..LoopConditions::default()
    };
    Ok(conditions.obs_ranges(env.name(), env.obs_dim())?)
}

fn check_dims(model: &Model<'_>, env: &dyn Env) -> Result<(), HilError> {
    let h = &model.header;
    if model.sensor_dim() != env.obs_dim() || h.act_dim as usize != env.action_dim() {
        return Err(HilError::Config(format!(
            "model has {} observations and {} actions, {} has {} and {}",
            model.sensor_dim(),
            h.act_dim,
            env.name(),
            env.obs_dim(),
            env.action_dim()
        )));
    }
    Ok(())
}

/// The float actor's (return, length) from `env.reset(Some(seed))`, unquantised, no faults, no
/// latency (a model with a command history keeps it, as the controller does).
///
/// It runs in a workspace of a controller's capacities, so a model no controller could run is
/// refused here too rather than evaluated as if it were deployable.
pub fn float_episode(
    model: &Model<'_>,
    env: &mut dyn Env,
    seed: u64,
) -> Result<(f64, usize), HilError> {
    let actor = F32Actor::new(model)?;
    let mut ws = Box::new(F32Workspace::new());
    let mut counters = Counters::default();
    let mut act = vec![0f32; env.action_dim()];
    let mut history = ActionHistory::<f32>::for_model(model);
    let mut input = vec![0f32; model.header.obs_dim as usize];
    let mut obs: Vec<f32> = env.reset(Some(seed)).iter().map(|&x| x as f32).collect();
    let (mut ret, mut steps) = (0.0, 0);
    loop {
        let n = history.input(&obs, &mut input).unwrap_or(0);
        actor.infer(&mut ws, &input[..n], &mut act, &mut counters)?;
        history.push(&act);
        let r = env.step(&act)?;
        ret += r.reward;
        steps += 1;
        if r.done() {
            return Ok((ret, steps));
        }
        obs = r.obs_f32();
    }
}

/// The firmware's status at the start (firmware backends), with the ELF whose footprint is
/// reported (where there is one).
type Built = (Hil, Option<PathBuf>, Option<Status>);

/// The HIL loop of `opts` on `env`: the backend started, the model loaded.
pub fn build(opts: &RunOptions, env: &dyn Env) -> Result<Built, HilError> {
    let buf = read_model(&opts.model)?;
    let model = parse(&buf, &opts.model)?;
    check_dims(&model, env)?;
    let range = obs_range(opts, env)?;
    let config = HilConfig {
        adc: Adc::new(opts.obs_bits, &range)?,
        pwm: Pwm::new(opts.act_bits, env.action_low(), env.action_high())?,
        latency: opts.latency,
        faults: opts.faults,
    };
    let (link, elf, status): (Box<dyn Link>, Option<PathBuf>, Option<Status>) = match opts.backend {
        Backend::Host => {
            let mut link = InProcessLink::new(HostMcu::new(buf.bytes()));
            // A model the controller refuses is reported now rather than at the first step.
            link.controller().status()?;
            // The footprint of the firmware that would run it, when it is built.
            let elf = QemuConfig::locate().ok().map(|c| c.elf);
            (Box::new(link), elf, None)
        }
        Backend::Qemu => {
            let qc = match &opts.qemu {
                Some(c) => c.clone(),
                None => QemuConfig::locate()?,
            };
            let mut mcu = QemuMcu::start(&qc)?;
            let status = mcu.load_model(buf.bytes())?;
            (Box::new(mcu), Some(qc.elf), Some(status))
        }
        Backend::Serial => {
            let so = opts.serial.as_ref().ok_or(HilError::Config(
                "the serial backend needs a port (--port PATH)".into(),
            ))?;
            let mut mcu = serial::connect(&so.port, so.baud, so.timeout)?;
            let status = load_unless_embedded(&mut mcu, buf.bytes())?;
            (Box::new(mcu), None, Some(status))
        }
    };
    Ok((Hil::new(link, config)?, elf, status))
}

/// Uploads `bytes` to a board unless its firmware already serves that very file: an
/// embedded-only firmware (a deployed controller) takes no uploads.
fn load_unless_embedded(mcu: &mut FrameLink, bytes: &[u8]) -> Result<Status, HilError> {
    let status = mcu.status()?;
    if status.model_crc == hil_link::model_crc(bytes) && status.model_len as usize == bytes.len() {
        return Ok(status);
    }
    if status.upload_capacity == 0 {
        return Err(HilError::Config(format!(
            "the firmware serves another model (CRC {:08x}) and takes no uploads: build it with \
             SNN_MODEL set to this model",
            status.model_crc
        )));
    }
    Ok(mcu.load_model(bytes)?)
}

/// Runs the HIL loop and the float actor on the same seeds and gathers the report.
pub fn run(opts: &RunOptions) -> Result<RunReport, HilError> {
    run_with_progress(opts, |_, _| {})
}

/// [`run`], calling `progress(e, row)` as soon as episode `e` (0-based) has finished.
pub fn run_with_progress(
    opts: &RunOptions,
    mut progress: impl FnMut(usize, &EpisodeRow),
) -> Result<RunReport, HilError> {
    let buf = read_model(&opts.model)?;
    let model = parse(&buf, &opts.model)?;
    let provenance = model.provenance();
    let env_name = resolve_env(
        &opts.model,
        opts.env.as_deref(),
        provenance.map(|p| p.env),
        opts.allow_env_mismatch,
    )?;
    let mut env = env::make(&env_name)?;
    let (mut hil, elf, status) = build(opts, &*env)?;
    let mut rows = Vec::new();
    let mut total = Episode::default();
    for e in 0..opts.episodes {
        let seed = opts.seed.wrapping_add(e as u64);
        let ep = hil.episode(&mut *env, seed, false)?;
        let (float_return, float_steps) = float_episode(&model, &mut *env, seed)?;
        let row = EpisodeRow {
            seed,
            hil_return: ep.ret,
            hil_steps: ep.steps,
            float_return,
            float_steps,
            dropped: ep.dropped,
            rejected: ep.rejected,
        };
        progress(e, &row);
        rows.push(row);
        total.steps += ep.steps;
        total.inferences += ep.inferences;
        total.dropped += ep.dropped;
        total.rejected += ep.rejected;
        total.tx_bytes += ep.tx_bytes;
        total.rx_bytes += ep.rx_bytes;
        total.sops += ep.sops;
        total.ticks += ep.ticks;
        total.max_ticks = total.max_ticks.max(ep.max_ticks);
        total.host_nanos += ep.host_nanos;
        if total.spikes.len() < ep.spikes.len() {
            total.spikes.resize(ep.spikes.len(), 0);
        }
        for (t, s) in total.spikes.iter_mut().zip(&ep.spikes) {
            *t += s;
        }
    }
    let n = total.inferences.max(1) as f64;
    let sops = total.sops as f64 / n;
    let energy = EnergyModel::PAPER.estimate(&Counters {
        sops: sops.round() as u64,
        dense_macs: model.dense_ann_macs(),
        macs: model.actor_macs(),
        ..Counters::default()
    });
    let qemu = opts.backend == Backend::Qemu;
    let serial = opts.backend == Backend::Serial;
    let per_inference = PerInference {
        inferences: total.inferences,
        instructions: qemu.then(|| guest_instructions(total.ticks) as f64 / n),
        max_instructions: qemu.then_some(guest_instructions(total.max_ticks)),
        core_ticks: serial.then(|| total.ticks as f64 / n),
        max_core_ticks: serial.then_some(total.max_ticks),
        clock: status.filter(|_| serial).map(|s| ClockReport {
            tick_source: s.tick_source,
            core_hz: s.core_hz,
            mean_us: total.ticks as f64 / n / s.core_hz.max(1) as f64 * 1e6,
        }),
        host_ns: (opts.backend == Backend::Host).then(|| total.host_nanos as f64 / n),
        spikes: total.spikes.iter().map(|&s| s as f64 / n).collect(),
        sops,
        snn_nj: energy.snn_nj,
        ann_nj: energy.ann_nj,
    };
    let steps = total.steps.max(1) as f64;
    let footprint = elf.map(FootprintReport::read).transpose()?;
    let mean =
        |f: fn(&EpisodeRow) -> f64| rows.iter().map(f).sum::<f64>() / rows.len().max(1) as f64;
    let (hil_mean, float_mean) = (mean(|r| r.hil_return), mean(|r| r.float_return));
    let range = obs_range(opts, &*env)?;
    Ok(RunReport {
        model: opts.model.clone(),
        provenance: provenance.map(ProvenanceReport::from),
        env: env_name,
        backend: opts.backend,
        seed: opts.seed,
        seeding: "episode e: env.reset(Some(seed + e)) for the HIL loop and the float actor; \
                  faults from ChaCha8 seeded with seed + e (stream 0x48494c)",
        settings: Settings {
            obs_bits: opts.obs_bits,
            obs_range: range,
            act_bits: opts.act_bits,
            latency: opts.latency,
            faults: opts.faults,
        },
        episodes: rows,
        hil_mean,
        float_mean,
        relative_difference: (hil_mean - float_mean) / float_mean.abs().max(f64::MIN_POSITIVE),
        per_inference,
        link: LinkReport {
            tx_bytes_per_step: total.tx_bytes as f64 / steps,
            rx_bytes_per_step: total.rx_bytes as f64 / steps,
            frames_dropped: total.dropped,
            frames_rejected: total.rejected,
        },
        footprint,
    })
}
