//! Export of a trained spiking actor to snn-core's model file, with the deployed actor's returns,
//! and evaluation of a model file on its task; or to a NIR graph for other SNN frameworks ([`nir`]).
//!
//! The exported file records its provenance (task, method, run, steps, seed, return, trainer
//! version) and must load on a controller ([`hil_link::load_model`]) before it is written.

pub mod nir;

use crate::checkpoint::Checkpoint;
use crate::checkpoint::state::restore_actor;
use crate::evaluate::{EvalLoop, evaluate, mean_std};
use crate::learner::{env_shape, spiking_actor};
use crate::run_dir::{Snapshot, write_atomic};
use crate::version::trainer_version;
use anyhow::{Context, Result, bail};
use hil_link::ControllerWorkspace;
type F32Workspace = snn_core::Workspace<
    snn_core::F32Path,
    { hil_link::WORKSPACE_STATE },
    { hil_link::WORKSPACE_WIDTH },
>;
use snn_core::{
    AlignedBuf, Counters, EnergyModel, F32Actor, FixedActor, Model, ModelSpec, NeuronKind,
    Provenance, Q16, WeightFormat,
};
use std::path::Path;

/// Returns, activity and energy of a model file's two paths on the same episodes.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ModelReturns {
    /// Returns of the f32 deployed actor per evaluation episode.
    pub float_returns: Vec<f64>,
    /// Returns of the fixed-point actor on the same episodes.
    pub fixed_returns: Vec<f64>,
    /// Mean synaptic operations per inference of the fixed-point actor.
    pub sops_per_inference: f64,
    /// Mean firing rate of each spiking layer.
    pub firing_rates: Vec<f64>,
    /// Energy per inference (nJ) of the spiking actor.
    pub snn_nj: f64,
    /// Energy per inference (nJ) of the dense ANN of the same shape.
    pub ann_nj: f64,
}

impl ModelReturns {
    /// Mean and std of the float and fixed-point returns.
    pub fn summary(&self) -> ((f64, f64), (f64, f64)) {
        (mean_std(&self.float_returns), mean_std(&self.fixed_returns))
    }
}

/// What an export wrote and measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExportReport {
    /// Bytes of the written model file.
    pub file_bytes: usize,
    /// The recorded task id.
    pub env: String,
    /// The recorded method, e.g. `pt-lif`.
    pub method: String,
    /// Env steps the actor was trained for.
    pub steps: u64,
    /// Encoder neurons whose trained width collapsed, exported at the smallest deployable one
    /// ([`crate::spiking::EXPORTED_MIN_ENC_SIGMA`]).
    pub collapsed_encoder_widths: usize,
    /// The measured returns, activity and energy.
    #[serde(flatten)]
    pub returns: ModelReturns,
}

/// Returns of `model`'s f32 actor on `episodes` episodes of `env` (fresh env seeded `seed`), in a
/// controller's workspace and the ideal loop, keeping the model's command history.
fn float_returns(model: &Model<'_>, env: &str, seed: u64, episodes: usize) -> Result<Vec<f64>> {
    if model.state_words() > hil_link::WORKSPACE_STATE
        || model.max_width() > hil_link::WORKSPACE_WIDTH
    {
        bail!("the actor is larger than a controller's workspace, so it cannot be evaluated here");
    }
    let actor = F32Actor::new(model)?;
    let mut ws = Box::new(F32Workspace::new());
    let mut c = Counters::default();
    let at = EvalLoop {
        history: model.control.history as usize,
        ..EvalLoop::ideal(env)
    };
    let (returns, _) = evaluate(at, seed, episodes, &mut |o, a| {
        actor
            .infer(&mut ws, o, a, &mut c)
            .expect("observation sizes match the model");
    })?;
    Ok(returns)
}

/// Runs the f32 and fixed-point actors of a quantised model file on `episodes` episodes of `env`
/// (fresh env seeded `seed`), in the controller's workspace and the ideal loop (a model with a
/// command history keeps it, as its controller does).
pub fn evaluate_model(bytes: &[u8], env: &str, seed: u64, episodes: usize) -> Result<ModelReturns> {
    let buf = AlignedBuf::new(bytes);
    let model = hil_link::load_model(buf.bytes())
        .map_err(|e| anyhow::anyhow!("a controller would refuse the model: {e:?}"))?;
    let float_returns = float_returns(&model, env, seed, episodes)?;
    let fixed_actor = FixedActor::new(&model)?;
    let at = EvalLoop {
        history: model.control.history as usize,
        ..EvalLoop::ideal(env)
    };

    let mut qws = Box::new(ControllerWorkspace::new());
    let (mut n, mut sops, mut spikes) = (0u64, 0u64, vec![0u64; model.layers.len() + 1]);
    let mut obs_q = vec![Q16::ZERO; model.header.obs_dim as usize];
    let mut act_q = vec![Q16::ZERO; model.header.act_dim as usize];
    let mut last = Counters::default();
    let (fixed_returns, _) = evaluate(at, seed, episodes, &mut |o, a| {
        o.iter()
            .zip(obs_q.iter_mut())
            .for_each(|(&x, q)| *q = Q16::saturating_from_num(x));
        fixed_actor
            .infer(&mut qws, &obs_q, &mut act_q, &mut last)
            .expect("observation sizes match the model");
        a.iter_mut().zip(&act_q).for_each(|(a, q)| *a = q.to_num());
        n += 1;
        sops += last.sops;
        spikes
            .iter_mut()
            .zip(&last.spikes)
            .for_each(|(s, &x)| *s += x as u64);
    })?;
    let n = n.max(1) as f64;
    let firing_rates = (1..last.populations)
        .map(|p| spikes[p] as f64 / n / (last.neurons[p] as f64 * last.timesteps as f64))
        .collect();
    let mean = Counters {
        sops: (sops as f64 / n) as u64,
        ..last
    };
    let energy = EnergyModel::PAPER.estimate(&mean);
    Ok(ModelReturns {
        float_returns,
        fixed_returns,
        sops_per_inference: sops as f64 / n,
        firing_rates,
        snn_nj: energy.snn_nj,
        ann_nj: energy.ann_nj,
    })
}

/// Writes the actor `which` of the run in `run` to `out` with `format` weights, after evaluating
/// both paths; an existing `out` is replaced only with `force`.
pub fn export(
    run: &Path,
    which: Snapshot,
    out: &Path,
    format: WeightFormat,
    episodes: usize,
    force: bool,
) -> Result<ExportReport> {
    if !format.is_quantised() {
        bail!("export writes a quantised model for the microcontroller: choose i16 or i8");
    }
    let report = out.with_extension("json");
    if report == out {
        bail!(
            "{}: the report goes beside the model as .json; give the model another extension (.snn)",
            out.display()
        );
    }
    for p in [out, report.as_path()] {
        refuse_existing(p, force)?;
    }
    let (ck, spec, collapsed) = trained_spec(run, which)?;
    let cfg = &ck.meta.config;
    let returns = evaluate_model(&spec.to_bytes(format)?, &cfg.env, cfg.seed + 100, episodes)?;
    let (method, version) = (cfg.method(), trainer_version());
    let run_name = run_name(run);
    let provenance = Provenance {
        env: &cfg.env,
        method: &method,
        run: &run_name,
        trainer_version: &version,
        steps: ck.meta.t,
        seed: cfg.seed,
        eval_return: mean_std(&returns.fixed_returns).0 as f32,
    };
    let bytes = spec.to_bytes_with_provenance(format, &provenance)?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_atomic(out, &bytes)?;
    Ok(ExportReport {
        file_bytes: bytes.len(),
        env: cfg.env.clone(),
        method,
        steps: ck.meta.t,
        collapsed_encoder_widths: collapsed,
        returns,
    })
}

/// Refuses to replace an existing `path` unless `force`.
fn refuse_existing(path: &Path, force: bool) -> Result<()> {
    if path.exists() && !force {
        bail!(
            "{} exists; choose another --out or pass --force to replace it",
            path.display()
        );
    }
    Ok(())
}

/// The run's checkpoint and its spiking actor as a model spec (with the loop record).
fn trained_spec(run: &Path, which: Snapshot) -> Result<(Checkpoint, ModelSpec, usize)> {
    let ck = Checkpoint::load(&which.path(run))?;
    let cfg = &ck.meta.config;
    if cfg.actor.neuron().is_none() {
        bail!(
            "run {} trained an ANN actor; only spiking actors can be exported",
            run.display()
        );
    }
    let shape = env_shape(cfg)?;
    let mut actor = spiking_actor(cfg, &shape)?;
    restore_actor(&ck, &mut actor)?;
    let spec = ModelSpec {
        control: cfg.conditions.record(),
        ..actor.to_model_spec(&shape.low, &shape.high)
    };
    let collapsed = actor.collapsed_encoder_widths();
    Ok((ck, spec, collapsed))
}

/// The run folder's name as recorded in provenance.
fn run_name(run: &Path) -> String {
    run.canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| run.display().to_string())
}

/// Where a NIR export takes its actor from.
#[derive(Clone, Copy, Debug)]
pub enum NirSource<'a> {
    /// A run folder's actor with `format` weights (f32 as trained, or the deployed quantised
    /// ones dequantised), its f32 actor evaluated on `episodes` episodes for the provenance.
    Run {
        /// The run folder (with checkpoint.bin).
        dir: &'a Path,
        /// Which of its actors.
        which: Snapshot,
        /// Weights the graph carries.
        format: WeightFormat,
        /// Evaluation episodes of the f32 actor.
        episodes: usize,
    },
    /// An exported model file, with the weights and provenance it stores.
    Model(&'a Path),
}

/// What a NIR export wrote.
#[derive(Clone, Debug)]
pub struct NirReport {
    /// Bytes of the written file.
    pub file_bytes: usize,
    /// Neuron model of the spiking layers.
    pub neuron: NeuronKind,
    /// Spiking layers (hidden layers and the output population).
    pub layers: usize,
    /// Weights the graph carries.
    pub weights: WeightFormat,
    /// Returns of the f32 actor (the network the graph describes), for a run source.
    pub float_returns: Option<Vec<f64>>,
}

/// Writes the actor of `source` as a NIR graph to `out` (docs/nir.md); an existing `out` is
/// replaced only with `force`.
pub fn export_nir(source: NirSource<'_>, out: &Path, force: bool) -> Result<NirReport> {
    refuse_existing(out, force)?;
    let (bytes, float_returns) = match source {
        NirSource::Run {
            dir,
            which,
            format,
            episodes,
        } => {
            let (ck, spec, _) = trained_spec(dir, which)?;
            let cfg = &ck.meta.config;
            let plain = AlignedBuf::new(&spec.to_bytes(format)?);
            let returns = float_returns(
                &Model::from_bytes(plain.bytes())?,
                &cfg.env,
                cfg.seed + 100,
                episodes,
            )?;
            let (method, version, run) = (cfg.method(), trainer_version(), run_name(dir));
            let provenance = Provenance {
                env: &cfg.env,
                method: &method,
                run: &run,
                trainer_version: &version,
                steps: ck.meta.t,
                seed: cfg.seed,
                eval_return: mean_std(&returns).0 as f32,
            };
            (
                spec.to_bytes_with_provenance(format, &provenance)?,
                Some(returns),
            )
        }
        NirSource::Model(path) => (
            std::fs::read(path).with_context(|| format!("reading {}", path.display()))?,
            None,
        ),
    };
    let buf = AlignedBuf::new(&bytes);
    let model = Model::from_bytes(buf.bytes())?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file_bytes =
        nir::write(&model, out).with_context(|| format!("exporting {}", out.display()))?;
    Ok(NirReport {
        file_bytes,
        neuron: model.header.neuron.kind,
        layers: model.layers.len(),
        weights: model.header.weights,
        float_returns,
    })
}
