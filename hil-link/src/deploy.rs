//! What a controller accepts as its model, defined once: the host backend, the firmware and the
//! trainer refuse exactly the same models.
//!
//! [`load_model`] checks a model file; [`check_shape`] checks the same limits on a shape alone,
//! before any model exists (e.g. before training one).

use crate::msg::{InferFault, MAX_OBS, MAX_OUTPUT_COUNTS, ModelFault};
use core::fmt;
use snn_core::model::{self, MAX_ACT, MAX_HIDDEN, MAX_POP, MAX_TIMESTEPS, MAX_WIDTH};
use snn_core::{
    Architecture, F32Path, FixedActor, FixedPath, Model, NeuronKind, WeightFormat, Workspace,
};

/// Neuron-state words of a controller's workspace (an Ant-shaped DN model needs about 2.4 k).
pub const WORKSPACE_STATE: usize = 8192;
/// Widest population a controller's workspace holds.
pub const WORKSPACE_WIDTH: usize = 1024;

/// The workspace every controller runs its inferences in.
pub type ControllerWorkspace = Workspace<FixedPath, WORKSPACE_STATE, WORKSPACE_WIDTH>;

/// The f32 reference path's workspace with a controller's capacities: a host evaluating a
/// deployable model's float actor needs no more, and one a controller cannot run fails there too.
pub type F32Workspace = Workspace<F32Path, WORKSPACE_STATE, WORKSPACE_WIDTH>;

/// Validates a model file and checks that a controller can run it on the fixed-point path.
///
/// Accepts a model iff its shape passes [`check_shape`] and its weights are quantised.
pub fn load_model(bytes: &[u8]) -> Result<Model<'_>, ModelFault> {
    let model = Model::from_bytes(bytes).map_err(|e| ModelFault::from(&e))?;
    if model.state_words() > WORKSPACE_STATE || model.max_width() > WORKSPACE_WIDTH {
        return Err(ModelFault::Unsupported(InferFault::WorkspaceTooSmall {
            state_words: model.state_words() as u32,
            width: model.max_width() as u32,
        }));
    }
    // Benchmark reports carry every output count and sensor frames at most MAX_OBS values, so
    // wider output populations and observations are refused.
    if model.header.output_neurons() > MAX_OUTPUT_COUNTS || model.header.obs_dim as usize > MAX_OBS
    {
        return Err(ModelFault::InconsistentSizes);
    }
    FixedActor::new(&model).map_err(|e| ModelFault::Unsupported(InferFault::from(&e)))?;
    Ok(model)
}

/// The CRC-32 a model file stores in its preamble, which identifies it (0 if too short).
pub fn model_crc(bytes: &[u8]) -> u32 {
    match bytes.get(12..16) {
        Some(b) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        None => 0,
    }
}

/// The sizes of an actor that decide whether a controller can run it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActorShape<'a> {
    /// Neuron model of the spiking layers (it sets the state words per neuron).
    pub neuron: NeuronKind,
    /// Encoder, decoder and intra-layer connections (each may add state words).
    pub arch: Architecture,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// Encoder neurons per observation dimension.
    pub enc_pop: usize,
    /// Output-population neurons per action dimension.
    pub dec_pop: usize,
    /// Hidden layer widths, input side first.
    pub hidden: &'a [usize],
    /// Timesteps per inference.
    pub timesteps: usize,
}

/// A size of an [`ActorShape`] that a limit applies to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Timesteps per inference.
    Timesteps,
    /// Observation dimension.
    ObsDim,
    /// Action dimension.
    ActDim,
    /// Encoder neurons per observation dimension.
    EncPop,
    /// Output neurons per action dimension.
    DecPop,
    /// Number of hidden layers.
    HiddenLayers,
    /// Width of hidden layer `i` (1-based, as people count layers).
    HiddenWidth(usize),
    /// Encoder neurons, obs_dim × enc_pop.
    EncoderNeurons,
    /// Output neurons, act_dim × dec_pop.
    OutputNeurons,
    /// Workspace state words ([`snn_core::model::state_words`]).
    StateWords,
}

/// A limit of the model format or of a controller, with the constant that defines it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Limit {
    /// Every size must be at least 1.
    NonZero,
    /// [`MAX_TIMESTEPS`]: timesteps per inference.
    MaxTimesteps,
    /// [`MAX_ACT`]: action dimensions.
    MaxAct,
    /// [`MAX_POP`]: neurons per encoded or decoded dimension.
    MaxPop,
    /// [`MAX_HIDDEN`]: hidden layers.
    MaxHidden,
    /// [`MAX_WIDTH`]: the widest population a model file may have.
    MaxWidth,
    /// [`MAX_OBS`]: observation values a sensor frame carries.
    MaxObs,
    /// [`WORKSPACE_WIDTH`]: the widest population a controller holds.
    WorkspaceWidth,
    /// [`WORKSPACE_STATE`]: the state words a controller holds.
    WorkspaceState,
    /// [`MAX_OUTPUT_COUNTS`]: output counts a benchmark report carries.
    MaxOutputCounts,
}

impl Limit {
    /// The limit's value: the smallest (for [`Limit::NonZero`]) or largest size allowed.
    pub const fn value(self) -> usize {
        match self {
            Limit::NonZero => 1,
            Limit::MaxTimesteps => MAX_TIMESTEPS as usize,
            Limit::MaxAct => MAX_ACT,
            Limit::MaxPop => MAX_POP as usize,
            Limit::MaxHidden => MAX_HIDDEN,
            Limit::MaxWidth => MAX_WIDTH,
            Limit::MaxObs => MAX_OBS,
            Limit::WorkspaceWidth => WORKSPACE_WIDTH,
            Limit::WorkspaceState => WORKSPACE_STATE,
            Limit::MaxOutputCounts => MAX_OUTPUT_COUNTS,
        }
    }

    /// The path of the constant that defines it (empty for [`Limit::NonZero`]).
    pub const fn constant(self) -> &'static str {
        match self {
            Limit::NonZero => "",
            Limit::MaxTimesteps => "snn_core::model::MAX_TIMESTEPS",
            Limit::MaxAct => "snn_core::model::MAX_ACT",
            Limit::MaxPop => "snn_core::model::MAX_POP",
            Limit::MaxHidden => "snn_core::model::MAX_HIDDEN",
            Limit::MaxWidth => "snn_core::model::MAX_WIDTH",
            Limit::MaxObs => "hil_link::MAX_OBS",
            Limit::WorkspaceWidth => "hil_link::WORKSPACE_WIDTH",
            Limit::WorkspaceState => "hil_link::WORKSPACE_STATE",
            Limit::MaxOutputCounts => "hil_link::MAX_OUTPUT_COUNTS",
        }
    }
}

/// Why [`check_shape`] refused a shape: which size, its value, and the limit it breaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LimitError {
    /// The size out of range.
    pub quantity: Quantity,
    /// Its value.
    pub value: usize,
    /// The limit it breaks.
    pub limit: Limit,
}

impl fmt::Display for LimitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.value;
        match self.quantity {
            Quantity::Timesteps => write!(f, "the model runs {v} timesteps per inference")?,
            Quantity::ObsDim => write!(f, "the observation has {v} dimensions")?,
            Quantity::ActDim => write!(f, "the action has {v} dimensions")?,
            Quantity::EncPop => write!(f, "the encoder has {v} neurons per dimension")?,
            Quantity::DecPop => write!(f, "the decoder has {v} neurons per dimension")?,
            Quantity::HiddenLayers => write!(f, "the model has {v} hidden layers")?,
            Quantity::HiddenWidth(i) => write!(f, "hidden layer {i} is {v} wide")?,
            Quantity::EncoderNeurons => {
                write!(f, "the encoder population (obs_dim × enc_pop) is {v} wide")?
            }
            Quantity::OutputNeurons => {
                write!(f, "the output population (act_dim × dec_pop) is {v} wide")?
            }
            Quantity::StateWords => write!(f, "the workspace needs {v} state words")?,
        }
        let (n, c) = (self.limit.value(), self.limit.constant());
        match self.limit {
            Limit::NonZero => write!(f, "; it must be at least {n}"),
            Limit::MaxTimesteps => write!(f, "; a model file holds up to {n} ({c})"),
            Limit::MaxAct => write!(f, "; a model file holds up to {n} action dimensions ({c})"),
            Limit::MaxPop => write!(f, "; a model file holds up to {n} per dimension ({c})"),
            Limit::MaxHidden => write!(f, "; a model file holds up to {n} hidden layers ({c})"),
            Limit::MaxWidth => write!(f, "; a model file holds populations up to {n} ({c})"),
            Limit::MaxObs => write!(f, "; a sensor frame carries up to {n} values ({c})"),
            Limit::WorkspaceWidth => write!(f, "; a controller holds populations up to {n} ({c})"),
            Limit::WorkspaceState => write!(f, "; a controller holds up to {n} state words ({c})"),
            Limit::MaxOutputCounts => {
                write!(f, "; a controller reports up to {n} output counts ({c})")
            }
        }
    }
}

impl core::error::Error for LimitError {}

/// Checks every limit that [`Model::from_bytes`] and [`load_model`] enforce on the sizes of a
/// model, without a model: `Ok` iff a quantised model of this shape (with valid parameters)
/// loads on a controller. The model format's limits are checked before the controller's.
pub fn check_shape(shape: &ActorShape<'_>) -> Result<(), LimitError> {
    let fail = |quantity, value, limit| {
        Err(LimitError {
            quantity,
            value,
            limit,
        })
    };
    let at_most = |quantity, value: usize, limit: Limit| {
        if value == 0 {
            fail(quantity, value, Limit::NonZero)
        } else if value > limit.value() {
            fail(quantity, value, limit)
        } else {
            Ok(())
        }
    };
    let s = shape;
    // The model format (snn_core::model's check_sizes).
    at_most(Quantity::Timesteps, s.timesteps, Limit::MaxTimesteps)?;
    if s.obs_dim == 0 {
        return fail(Quantity::ObsDim, 0, Limit::NonZero);
    }
    at_most(Quantity::ActDim, s.act_dim, Limit::MaxAct)?;
    at_most(Quantity::EncPop, s.enc_pop, Limit::MaxPop)?;
    at_most(Quantity::DecPop, s.dec_pop, Limit::MaxPop)?;
    if s.hidden.len() > MAX_HIDDEN {
        return fail(Quantity::HiddenLayers, s.hidden.len(), Limit::MaxHidden);
    }
    // Saturating, so a huge obs_dim is reported as an over-wide encoder (which also keeps it
    // inside the file's u16 field); act_dim and both populations are bounded by now.
    let encoder = s.obs_dim.saturating_mul(s.enc_pop);
    let output = s.act_dim * s.dec_pop;
    at_most(Quantity::EncoderNeurons, encoder, Limit::MaxWidth)?;
    for (i, &w) in s.hidden.iter().enumerate() {
        at_most(Quantity::HiddenWidth(i + 1), w, Limit::MaxWidth)?;
    }
    at_most(Quantity::OutputNeurons, output, Limit::MaxWidth)?;
    // The controller (load_model).
    at_most(Quantity::ObsDim, s.obs_dim, Limit::MaxObs)?;
    at_most(Quantity::EncoderNeurons, encoder, Limit::WorkspaceWidth)?;
    for (i, &w) in s.hidden.iter().enumerate() {
        at_most(Quantity::HiddenWidth(i + 1), w, Limit::WorkspaceWidth)?;
    }
    at_most(Quantity::OutputNeurons, output, Limit::WorkspaceWidth)?;
    at_most(Quantity::OutputNeurons, output, Limit::MaxOutputCounts)?;
    let sizes = model::StateSizes {
        encoder_neurons: encoder,
        first_width: s.hidden.first().copied().unwrap_or(output),
        spiking_neurons: s.hidden.iter().sum::<usize>() + output,
        output_neurons: output,
        act_dim: s.act_dim,
    };
    let words = model::state_words(s.neuron, &s.arch, &sizes);
    at_most(Quantity::StateWords, words, Limit::WorkspaceState)
}

/// How a deployed model stores its spiking layers' weights: the quantised formats a controller
/// runs (the one choice the trainer's `export` and `firmware-sim random-model` offer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Quant {
    /// i16 weights with per-layer power-of-two scales.
    I16,
    /// i8 weights with per-layer power-of-two scales.
    I8,
}

impl From<Quant> for WeightFormat {
    fn from(q: Quant) -> WeightFormat {
        match q {
            Quant::I16 => WeightFormat::I16,
            Quant::I8 => WeightFormat::I8,
        }
    }
}
