//! Export of a trained spiking actor to snn-core's model file, with the deployed actor's returns,
//! and evaluation of a model file on its task.
//!
//! The exported file records its provenance (task, method, run, steps, seed, return, trainer
//! version) and must load on a controller ([`hil_link::load_model`]) before it is written.

use crate::checkpoint::Checkpoint;
use crate::checkpoint::state::restore_actor;
use crate::evaluate::{EvalLoop, evaluate, mean_std};
use crate::learner::{env_shape, spiking_actor};
use crate::run_dir::{CHECKPOINT, write_atomic};
use crate::version::trainer_version;
use anyhow::{Context, Result, bail};
use hil_link::ControllerWorkspace;
type F32Workspace = snn_core::Workspace<
    snn_core::F32Path,
    { hil_link::WORKSPACE_STATE },
    { hil_link::WORKSPACE_WIDTH },
>;
use snn_core::{
    AlignedBuf, Counters, EnergyModel, F32Actor, FixedActor, Provenance, Q16, WeightFormat,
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
    /// The measured returns, activity and energy.
    #[serde(flatten)]
    pub returns: ModelReturns,
}

/// Runs the f32 and fixed-point actors of a quantised model file on `episodes` episodes of `env`
/// (fresh env seeded `seed`), in the controller's workspace and the ideal loop (a model with a
/// command history keeps it, as its controller does).
pub fn evaluate_model(bytes: &[u8], env: &str, seed: u64, episodes: usize) -> Result<ModelReturns> {
    let buf = AlignedBuf::new(bytes);
    let model = hil_link::load_model(buf.bytes())
        .map_err(|e| anyhow::anyhow!("a controller would refuse the model: {e:?}"))?;
    let float_actor = F32Actor::new(&model)?;
    let fixed_actor = FixedActor::new(&model)?;
    let mut fws = Box::new(F32Workspace::new());
    let mut c = Counters::default();
    let at = EvalLoop {
        history: model.control.history as usize,
        ..EvalLoop::ideal(env)
    };
    let (float_returns, _) = evaluate(at, seed, episodes, &mut |o, a| {
        float_actor
            .infer(&mut fws, o, a, &mut c)
            .expect("observation sizes match the model");
    })?;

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

/// Writes the actor of the run in `run` to `out` with `format` weights, after evaluating both
/// paths; an existing `out` is replaced only with `force`.
pub fn export(
    run: &Path,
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
        if p.exists() && !force {
            bail!(
                "{} exists; choose another --out or pass --force to replace it",
                p.display()
            );
        }
    }
    let ck = Checkpoint::load(&run.join(CHECKPOINT))?;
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
    let spec = snn_core::ModelSpec {
        control: cfg.conditions.record(),
        ..actor.to_model_spec(&shape.low, &shape.high)
    };
    let returns = evaluate_model(&spec.to_bytes(format)?, &cfg.env, cfg.seed + 100, episodes)?;
    let (method, version) = (cfg.method(), trainer_version());
    let run_name = run
        .canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| run.display().to_string());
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
        returns,
    })
}
