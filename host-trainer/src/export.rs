//! Export of a trained spiking actor to snn-core's model file, with the deployed actor's returns.

use crate::checkpoint::Checkpoint;
use crate::train::{CHECKPOINT, build_spiking, evaluate, mean_std, write_atomic};
use anyhow::{Context, Result, bail};
use mujoco_tasks as env;
use snn_core::{
    AlignedBuf, Counters, EnergyModel, F32Actor, F32Path, FixedActor, FixedPath, Q16, WeightFormat,
    Workspace,
};
use std::path::Path;

/// Neuron-state words and width of the host-side workspaces (any 256-256 task actor fits).
const STATE: usize = 16_384;
const WIDTH: usize = 4_096;

/// What an export measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExportReport {
    /// Bytes of the written model file.
    pub file_bytes: usize,
    /// Returns of the f32 deployed actor per evaluation episode.
    pub float_returns: Vec<f64>,
    /// Returns of the fixed-point actor on the same episodes.
    pub fixed_returns: Vec<f64>,
    /// Mean synaptic operations per inference of the fixed-point actor.
    pub sops_per_inference: f64,
    /// Mean firing rate of each spiking layer.
    pub firing_rates: Vec<f64>,
    /// Energy per inference (nJ) of the spiking actor and of a dense ANN of the same shape.
    pub snn_nj: f64,
    /// Energy per inference (nJ) of the dense ANN of the same shape.
    pub ann_nj: f64,
}

/// Writes the actor of the run in `run` to `out` with `format` weights and evaluates both paths.
pub fn export(
    run: &Path,
    out: &Path,
    format: WeightFormat,
    episodes: usize,
) -> Result<ExportReport> {
    if !format.is_quantised() {
        bail!("export writes a quantised model for the microcontroller: choose i16 or i8");
    }
    let ck = Checkpoint::load(&run.join(CHECKPOINT))?;
    let cfg = &ck.meta.config;
    if cfg.actor.neuron().is_none() {
        bail!(
            "run {} trained an ANN actor; only spiking actors can be exported",
            run.display()
        );
    }
    let mut td3 = build_spiking(cfg)?;
    let weights = ck.array("actor")?;
    if weights.len() != td3.actor.params.values.len() {
        bail!(
            "checkpoint actor has {} parameters, the configuration {}",
            weights.len(),
            td3.actor.params.values.len()
        );
    }
    td3.actor.params.values.copy_from_slice(weights);
    let probe = env::make(&cfg.env)?;
    let spec = td3
        .actor
        .to_model_spec(probe.action_low(), probe.action_high());
    let float_buf = AlignedBuf::new(&spec.to_bytes(WeightFormat::F32)?);
    let bytes = spec.to_bytes(format)?;
    let fixed_buf = AlignedBuf::new(&bytes);
    let (fm, qm) = (float_buf.model()?, fixed_buf.model()?);
    let float_actor = F32Actor::new(&fm)?;
    let fixed_actor = FixedActor::new(&qm)?;
    let seed = cfg.seed + 100;

    let mut fws = Box::new(Workspace::<F32Path, STATE, WIDTH>::new());
    let mut c = Counters::default();
    let (float_returns, _) = evaluate(&cfg.env, seed, episodes, &mut |o, a| {
        float_actor
            .infer(&mut fws, o, a, &mut c)
            .expect("observation sizes match the model");
    })?;

    let mut qws = Box::new(Workspace::<FixedPath, STATE, WIDTH>::new());
    let (mut n, mut sops, mut spikes) = (0u64, 0u64, vec![0u64; qm.layers.len() + 1]);
    let mut obs_q = vec![Q16::ZERO; qm.header.obs_dim as usize];
    let mut act_q = vec![Q16::ZERO; qm.header.act_dim as usize];
    let mut last = Counters::default();
    let (fixed_returns, _) = evaluate(&cfg.env, seed, episodes, &mut |o, a| {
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
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_atomic(out, &bytes)?;
    Ok(ExportReport {
        file_bytes: bytes.len(),
        float_returns,
        fixed_returns,
        sops_per_inference: sops as f64 / n,
        firing_rates,
        snn_nj: energy.snn_nj,
        ann_nj: energy.ann_nj,
    })
}

impl ExportReport {
    /// Mean and std of the float and fixed-point returns.
    pub fn summary(&self) -> ((f64, f64), (f64, f64)) {
        (mean_std(&self.float_returns), mean_std(&self.fixed_returns))
    }
}
