//! The in-process backend: snn-core's fixed-point path with the firmware's rules.

use crate::controller::{Controller, ControllerError, Cost, Inference};
use hil_link::{
    ControlState, ControllerWorkspace, FirmwareError, InferFault, MAX_OBS, McuState, ModelFault,
    Observation, PROTOCOL_VERSION, Propagation, Status, TickSource,
};
use snn_core::{AlignedBuf, Counters, FixedActor, Q16};
use std::time::Instant;

/// A simulated MCU in this process: same model checks, same workspace, same arithmetic.
pub struct HostMcu {
    model: AlignedBuf,
    fault: Option<ModelFault>,
    ws: Box<ControllerWorkspace>,
    control: Option<ControlState>,
}

impl HostMcu {
    /// A controller running `bytes`; a refused model leaves it faulted, as the firmware does.
    pub fn new(bytes: &[u8]) -> Self {
        let model = AlignedBuf::new(bytes);
        let (fault, control) = match hil_link::load_model(model.bytes()) {
            Ok(m) => (None, Some(ControlState::new(&m))),
            Err(f) => (Some(f), None),
        };
        HostMcu {
            model,
            fault,
            ws: Box::new(ControllerWorkspace::new()),
            control,
        }
    }

    fn run(&mut self, obs_bits: &[i32], kernel: Propagation) -> Result<Inference, ControllerError> {
        if let Some(f) = self.fault {
            return Err(ControllerError::Firmware(FirmwareError::Model(f)));
        }
        let model = hil_link::load_model(self.model.bytes())
            .map_err(|f| ControllerError::Firmware(FirmwareError::Model(f)))?;
        let actor = FixedActor::new(&model)
            .map_err(|e| ControllerError::Firmware(FirmwareError::Infer(InferFault::from(&e))))?
            .with_kernel(kernel);
        let obs: Vec<Q16> = obs_bits.iter().map(|&b| Q16::from_bits(b)).collect();
        let mut action = vec![Q16::ZERO; model.header.act_dim as usize];
        let mut counters = Counters::default();
        let start = Instant::now();
        let result = actor.infer(&mut *self.ws, &obs, &mut action, &mut counters);
        let nanos = start.elapsed().as_nanos() as u64;
        result
            .map_err(|e| ControllerError::Firmware(FirmwareError::Infer(InferFault::from(&e))))?;
        Ok(Inference {
            action_bits: action.iter().map(|q| q.to_bits()).collect(),
            spikes: counters.spikes[..counters.populations].to_vec(),
            sops: counters.sops,
            output_counts: self.ws.output_counts()[..model.header.output_neurons()].to_vec(),
            cost: Cost::HostNanos(nanos),
        })
    }
}

impl Controller for HostMcu {
    fn status(&mut self) -> Result<Status, ControllerError> {
        if let Some(f) = self.fault {
            return Err(ControllerError::Firmware(FirmwareError::Model(f)));
        }
        let bytes = self.model.bytes();
        let model = hil_link::load_model(bytes)
            .map_err(|f| ControllerError::Firmware(FirmwareError::Model(f)))?;
        Ok(Status {
            protocol: PROTOCOL_VERSION,
            state: McuState::Ready,
            obs_dim: model.sensor_dim() as u16,
            act_dim: model.header.act_dim,
            model_crc: hil_link::model_crc(bytes),
            model_len: bytes.len() as u32,
            upload_capacity: u32::MAX,
            rejected_frames: 0,
            // In process there is no core clock: inference time is wall-clock nanoseconds.
            tick_source: TickSource::SysTick,
            core_hz: 0,
        })
    }

    fn load_model(&mut self, bytes: &[u8]) -> Result<Status, ControllerError> {
        if let Some(f) = self.fault {
            return Err(ControllerError::Firmware(FirmwareError::Model(f)));
        }
        *self = HostMcu::new(bytes);
        self.status()
    }

    fn reset(&mut self, seq: u16) -> Result<Status, ControllerError> {
        let status = self.status()?;
        if let Some(c) = self.control.as_mut() {
            c.reset(seq);
        }
        Ok(status)
    }

    fn sense(&mut self, seq: u16, obs: &Observation) -> Result<Inference, ControllerError> {
        let mut bits = heapless::Vec::<i32, MAX_OBS>::new();
        obs.to_q16(&mut bits)
            .map_err(|e| ControllerError::Firmware(FirmwareError::Adc(e)))?;
        let Some(control) = self.control.as_mut() else {
            return Err(self
                .status()
                .err()
                .unwrap_or(ControllerError::Unexpected("Sense")));
        };
        // The firmware's rule, on the same Q15.16 values (hil_link::ControlState).
        let mut input: Vec<Q16> = bits.iter().map(|&b| Q16::from_bits(b)).collect();
        input.resize(MAX_OBS, Q16::ZERO);
        let n = control
            .input(seq, &mut input, bits.len())
            .map_err(|f| ControllerError::Firmware(FirmwareError::Infer(f)))?;
        let input_bits: Vec<i32> = input[..n].iter().map(|q| q.to_bits()).collect();
        let mut inference = self.run(&input_bits, Propagation::Event)?;
        if let Some(c) = self.control.as_mut() {
            let action: Vec<Q16> = inference
                .action_bits
                .iter()
                .map(|&b| Q16::from_bits(b))
                .collect();
            c.issued(&action);
        }
        inference.output_counts.clear();
        Ok(inference)
    }

    fn bench(
        &mut self,
        obs_bits: &[i32],
        kernel: Propagation,
    ) -> Result<Inference, ControllerError> {
        self.run(obs_bits, kernel)
    }
}
