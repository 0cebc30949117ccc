//! What a controller accepts as its model: shared so the host backend refuses exactly what the
//! firmware refuses.

use crate::msg::{InferFault, MAX_OUTPUT_COUNTS, ModelFault};
use snn_core::{FixedActor, FixedPath, Model, Workspace};

/// Neuron-state words of a controller's workspace (an Ant-shaped DN model needs about 2.4 k).
pub const WORKSPACE_STATE: usize = 8192;
/// Widest population a controller's workspace holds.
pub const WORKSPACE_WIDTH: usize = 1024;

/// The workspace every controller runs its inferences in.
pub type ControllerWorkspace = Workspace<FixedPath, WORKSPACE_STATE, WORKSPACE_WIDTH>;

/// Validates a model file and checks that a controller can run it on the fixed-point path.
pub fn load_model(bytes: &[u8]) -> Result<Model<'_>, ModelFault> {
    let model = Model::from_bytes(bytes).map_err(|e| ModelFault::from(&e))?;
    if model.state_words() > WORKSPACE_STATE || model.max_width() > WORKSPACE_WIDTH {
        return Err(ModelFault::Unsupported(InferFault::WorkspaceTooSmall {
            state_words: model.state_words() as u32,
            width: model.max_width() as u32,
        }));
    }
    // Benchmark reports carry every output count, so wider output populations are refused.
    if model.header.output_neurons() > MAX_OUTPUT_COUNTS {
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
