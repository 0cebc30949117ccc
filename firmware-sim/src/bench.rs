//! Instructions per inference on QEMU Cortex-M4 for task-shaped random models.
//!
//! Models follow snn-core's test recipe (PyTorch-default initialisation with gain 2, positive
//! bias offset, reference encoder), which gives trained-actor-like firing of 15–35 %. Each
//! configuration is uploaded to one firmware instance and run on the same random observations
//! on both kernels; every QEMU result is checked bit for bit against [`HostMcu`]. When the
//! firmware built with snn-core's `dsp` feature is present (see [`dsp_elf`]), its event kernel
//! is measured on the same observations too.

use crate::controller::{Controller, ControllerError, Cost};
use crate::host::HostMcu;
use crate::qemu::{QemuConfig, QemuMcu};
use hil_link::Propagation;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snn_core::neuron::DnThetaUSign;
use snn_core::{Architecture, Decoder, Encoder, ModelSpec, NeuronKind, Q16, WeightFormat};
use std::path::{Path, PathBuf};

/// A task's observation and action dimensions.
#[derive(Clone, Copy, Debug)]
pub struct Shape {
    /// Task name.
    pub name: &'static str,
    /// Observation dimension.
    pub obs: usize,
    /// Action dimension.
    pub act: usize,
}

/// Hopper-v4: 11 observations, 3 actions.
pub const HOPPER: Shape = Shape {
    name: "Hopper",
    obs: 11,
    act: 3,
};
/// Ant-v4 (without contact forces): 27 observations, 8 actions.
pub const ANT: Shape = Shape {
    name: "Ant",
    obs: 27,
    act: 8,
};
/// Hidden widths of the benchmarked actors.
pub const HIDDEN: [usize; 2] = [256, 256];
/// Neurons per observation / action dimension.
const POP: usize = 10;

/// The architectures the bench measures: the PT paper's SAN and the published baselines'.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Arch {
    /// LIF neurons, spike encoder, rate decoder (PT-LIF's network).
    PtLif,
    /// MDC-SAN: DN neurons (θu sign minus), current encoder, rate decoder.
    MdcSan,
    /// ILC-SAN: CLIF neurons, intra-layer connections, last-membrane decoder.
    IlcSan,
}

/// A random LIF actor of `shape` with two hidden layers of 256, T = 5 (snn-core's test recipe
/// at gain 2).
pub fn random_spec(seed: u64, shape: Shape) -> ModelSpec {
    random_spec_of(seed, shape, Arch::PtLif)
}

/// A random actor of `shape` and architecture `arch` (DN at gain 1, the others at gain 2, which
/// keeps every kind's firing in the 15-40 % of trained actors; the membrane decoder's weights
/// divided by T, so its integrator stays inside tanh's slope).
pub fn random_spec_of(seed: u64, shape: Shape, arch: Arch) -> ModelSpec {
    let (kind, gain) = match arch {
        Arch::PtLif => (NeuronKind::Lif, 2.0),
        Arch::MdcSan => (NeuronKind::Dn, 1.0),
        Arch::IlcSan => (NeuronKind::Clif, 2.0),
    };
    let mut spec = snn_core::random_spec(seed, kind, shape.obs, shape.act, &HIDDEN, gain);
    let p = Architecture::POPSAN;
    let record = match arch {
        Arch::PtLif => p,
        Arch::MdcSan => {
            spec.neuron.dn_theta_u_sign = DnThetaUSign::Minus;
            Architecture {
                encoder: Encoder::Current,
                ..p
            }
        }
        Arch::IlcSan => {
            let t = spec.timesteps as f32;
            spec.dec_w.iter_mut().for_each(|w| *w /= t);
            spec.dec_b.iter_mut().for_each(|b| *b /= t);
            Architecture {
                decoder: Decoder::LastMem,
                intra: true,
                ..p
            }
        }
    };
    snn_core::with_architecture(spec, record, seed)
}

/// `spec` with every weight scaled by 0.03 but one per layer at 1.0, which sets the i16 scale.
///
/// Its i16 sums provably fit an i16 (the random models' do not), so the `dsp` firmware runs its
/// SADD16 kernel on it: the bench's check of that kernel against the host. Firing is low.
pub fn small_weights(mut spec: ModelSpec) -> ModelSpec {
    for layer in &mut spec.layers {
        layer.weights.iter_mut().for_each(|w| *w *= 0.03);
        layer.weights[0] = 1.0;
    }
    spec
}

/// The Hopper shape with [`small_weights`] (named for the table).
const HOPPER_SMALL: Shape = Shape {
    name: "Hopper small-w",
    ..HOPPER
};

/// Observations in the range MuJoCo tasks produce, as Q15.16 bits.
pub fn random_obs(rng: &mut ChaCha8Rng, n: usize) -> Vec<i32> {
    (0..n)
        .map(|_| {
            let x = rng.random_range(-1.0f32..1.0) * rng.random_range(0.0f32..3.0);
            Q16::from_num(x).to_bits()
        })
        .collect()
}

/// The bench's `samples` observations of dimension `dim` for `seed`.
pub fn observations(seed: u64, samples: usize, dim: usize) -> Vec<Vec<i32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0b5);
    (0..samples).map(|_| random_obs(&mut rng, dim)).collect()
}

/// A benchmarked kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchKernel {
    /// Dense multiply-accumulate (default firmware).
    Dense,
    /// Event-driven i32 accumulation (default firmware).
    Event,
    /// Event-driven, firmware built with `--features dsp`: packed i16 lanes where provably safe.
    EventDsp,
}

impl BenchKernel {
    /// The kernel the request asks for.
    fn choice(self) -> Propagation {
        match self {
            BenchKernel::Dense => Propagation::Dense,
            BenchKernel::Event | BenchKernel::EventDsp => Propagation::Event,
        }
    }
}

/// The `dsp` firmware: `HIL_FIRMWARE_DSP_ELF`, else where `./scripts/setup.sh` builds it.
pub fn dsp_elf() -> PathBuf {
    std::env::var_os("HIL_FIRMWARE_DSP_ELF")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../firmware/target/dsp/thumbv7em-none-eabihf/release")
                .join(crate::qemu::FIRMWARE_NAME)
        })
}

/// One row of the benchmark table.
#[derive(Clone, Debug)]
pub struct Row {
    /// Task shape.
    pub shape: Shape,
    /// Weight format.
    pub format: WeightFormat,
    /// Propagation.
    pub kernel: BenchKernel,
    /// Model file size in bytes.
    pub model_bytes: usize,
    /// Median guest instructions per inference.
    pub median_insns: u64,
    /// Smallest and largest.
    pub range: (u64, u64),
    /// Mean firing rate of the spiking layers.
    pub firing: f32,
    /// Mean synaptic operations per inference.
    pub sops: u64,
    /// Dense multiply-accumulates per inference (the current encoder's first layer).
    pub macs: u64,
}

/// Why the benchmark stopped.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A controller failed.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// The model writer refused the random model.
    #[error("model writer: {0}")]
    Model(snn_core::ModelError),
    /// QEMU and the host disagree.
    #[error("{0}: QEMU and host results differ")]
    Mismatch(String),
}

/// Runs `samples` observations per configuration of architecture `arch` on QEMU (one instance
/// per firmware build).
pub fn run(
    config: &QemuConfig,
    samples: usize,
    seed: u64,
    arch: Arch,
) -> Result<Vec<Row>, BenchError> {
    let mut qemu = QemuMcu::start(config)?;
    let dsp_path = dsp_elf();
    let mut dsp = if dsp_path.is_file() {
        let dsp_config = QemuConfig {
            elf: dsp_path,
            ..config.clone()
        };
        Some(QemuMcu::start(&dsp_config)?)
    } else {
        eprintln!(
            "bench: no dsp firmware at {} (./scripts/setup.sh builds it); EventDsp rows skipped",
            dsp_path.display()
        );
        None
    };
    let mut rows = Vec::new();
    let cases = [HOPPER, ANT]
        .into_iter()
        .flat_map(|shape| [(shape, WeightFormat::I16), (shape, WeightFormat::I8)])
        .chain((dsp.is_some() && arch == Arch::PtLif).then_some((HOPPER_SMALL, WeightFormat::I16)));
    for (shape, format) in cases {
        let spec = random_spec_of(seed, shape, arch);
        let spec = if shape.name == HOPPER_SMALL.name {
            small_weights(spec)
        } else {
            spec
        };
        let bytes = spec.to_bytes(format).map_err(BenchError::Model)?;
        qemu.load_model(&bytes)?;
        if let Some(d) = dsp.as_mut() {
            d.load_model(&bytes)?;
        }
        let mut host = HostMcu::new(&bytes);
        let obs = observations(seed, samples, shape.obs);
        let macs = snn_core::AlignedBuf::new(&bytes)
            .model()
            .map_err(BenchError::Model)?
            .actor_macs();
        let mut config = Config {
            shape,
            format,
            model_bytes: bytes.len(),
            obs: &obs,
            host: &mut host,
            macs,
        };
        for kernel in [BenchKernel::Dense, BenchKernel::Event] {
            rows.push(config.measure(&mut qemu, kernel)?);
        }
        if let Some(d) = dsp.as_mut() {
            rows.push(config.measure(d, BenchKernel::EventDsp)?);
        }
    }
    Ok(rows)
}

/// One model on its observations, with the host reference to check against.
struct Config<'a> {
    shape: Shape,
    format: WeightFormat,
    model_bytes: usize,
    obs: &'a [Vec<i32>],
    host: &'a mut HostMcu,
    macs: u64,
}

impl Config<'_> {
    /// Runs every observation on `qemu` with `kernel`, checking each result against the host.
    fn measure(&mut self, qemu: &mut QemuMcu, kernel: BenchKernel) -> Result<Row, BenchError> {
        let (shape, format) = (self.shape, self.format);
        let mut insns = Vec::new();
        let (mut fired, mut slots, mut sops) = (0u64, 0u64, 0u64);
        for o in self.obs {
            let got = qemu.bench(o, kernel.choice())?;
            let want = self.host.bench(o, kernel.choice())?;
            if (&got.action_bits, &got.spikes, &got.output_counts)
                != (&want.action_bits, &want.spikes, &want.output_counts)
            {
                return Err(BenchError::Mismatch(format!(
                    "{} {format:?} {kernel:?}",
                    shape.name
                )));
            }
            if let Cost::Instructions(n) = got.cost {
                insns.push(n);
            }
            let layer_neurons: u64 = HIDDEN.iter().sum::<usize>() as u64 + (shape.act * POP) as u64;
            fired += got.spikes[1..].iter().map(|&s| s as u64).sum::<u64>();
            slots += layer_neurons * 5;
            sops += got.sops;
        }
        insns.sort_unstable();
        Ok(Row {
            shape,
            format,
            kernel,
            model_bytes: self.model_bytes,
            median_insns: insns.get(insns.len() / 2).copied().unwrap_or(0),
            range: (
                insns.first().copied().unwrap_or(0),
                insns.last().copied().unwrap_or(0),
            ),
            firing: fired as f32 / slots.max(1) as f32,
            sops: sops / self.obs.len().max(1) as u64,
            macs: self.macs,
        })
    }
}
