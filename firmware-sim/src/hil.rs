//! The hardware-in-the-loop loop: MuJoCo plant, ADC, byte link, controller, PWM, in lockstep.
//!
//! Every control period (the env's `dt`) the plant samples the observation through the
//! [`Adc`], sends a `Sense` frame over the byte link and applies the command of the `Actuate`
//! frame it gets back through the [`Pwm`] stage. The loop's conditions are
//! [`loop_conditions::PlantLoop`]'s, the same the trainer trains under: faults act on the sensor
//! value and on the request frame; a step without a valid reply (dropped or rejected frame)
//! holds the last command; with latency `L` the command computed from observation `k` is applied
//! at step `k + L`; until the first command arrives the plant applies the neutral command. Each
//! episode starts with a `Reset` request, so a controller with a command history starts it
//! neutral, as in training.

use crate::controller::{Controller, ControllerError, Cost};
use crate::footprint::FootprintError;
use crate::link::FrameLink;
use crate::qemu::QemuMcu;
use hil_link::{Activity, Actuation, MAX_FRAME, MAX_RAW, REJECTED_SEQ, Request, Response};
use loop_conditions::{
    Adc, ConditionsError, FaultConfig, LoopConditions, PlantLoop, Pwm, WireFate, corrupt,
};
use mujoco_tasks::{Env, EnvError};
use snn_core::{InferError, ModelError};
use std::path::PathBuf;

/// Why a hardware-in-the-loop run failed.
#[derive(Debug, thiserror::Error)]
pub enum HilError {
    /// The model file could not be read.
    #[error("cannot read model {path}: {source}")]
    ReadModel {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The model file is not a valid model.
    #[error("{path} is not a valid model file: {source}")]
    Model {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        source: ModelError,
    },
    /// The environment could not be made or stepped.
    #[error("environment: {0}")]
    Env(#[from] EnvError),
    /// The controller backend failed.
    #[error("controller: {0}")]
    Controller(#[from] ControllerError),
    /// The float reference actor refused the model or an observation.
    #[error("float actor: {0}")]
    Infer(#[from] InferError),
    /// The firmware ELF's footprint could not be read.
    #[error("footprint: {0}")]
    Footprint(#[from] FootprintError),
    /// A run parameter is invalid or the model does not fit the task.
    #[error("{0}")]
    Config(String),
    /// A loop condition is invalid.
    #[error("{0}")]
    Conditions(#[from] ConditionsError),
    /// The task asked for is not the one the model records it was trained on.
    #[error(
        "{} was trained on {recorded}, not {requested} (allow_env_mismatch, \
         --allow-env-mismatch on the command line, runs it anyway)",
        model.display()
    )]
    EnvMismatch {
        /// The model file.
        model: PathBuf,
        /// The task asked for.
        requested: String,
        /// The task in the model's provenance record.
        recorded: String,
    },
    /// No task was asked for and the model records none.
    #[error(
        "{} records no task (a version-1 file, or written without provenance): name it \
         (--env on the command line)",
        model.display()
    )]
    NoEnv {
        /// The model file.
        model: PathBuf,
    },
    /// The controller answered a sensor frame with something else than an actuator frame.
    #[error("protocol: {0}")]
    Protocol(&'static str),
}

/// One reply on the byte link, as the plant decoded it.
#[derive(Clone, Debug)]
pub struct Reply {
    /// Sequence number of the reply frame.
    pub seq: u16,
    /// The decoded message.
    pub response: Response,
    /// Bytes of the reply frame on the wire, delimiter included.
    pub bytes: u64,
    /// Wall-clock nanoseconds of the inference (in-process backend only).
    pub host_nanos: Option<u64>,
}

/// A controller reached through bytes: one request frame in, one reply frame out.
pub trait Link {
    /// Sends `frame` (possibly damaged) and returns the controller's reply.
    fn exchange(&mut self, frame: &[u8]) -> Result<Reply, ControllerError>;
}

/// A firmware reached over a [`crate::link::FrameLink`] (QEMU, a serial port).
pub trait FramePeer {
    /// Sends `frame` as it is and returns the next reply with its sequence number.
    fn send_frame(&mut self, frame: &[u8]) -> Result<(u16, Response), ControllerError>;
    /// Reply bytes received so far.
    fn bytes_received(&self) -> u64;
}

impl FramePeer for QemuMcu {
    fn send_frame(&mut self, frame: &[u8]) -> Result<(u16, Response), ControllerError> {
        self.transact_frame(frame)
    }

    fn bytes_received(&self) -> u64 {
        self.stats().bytes_received
    }
}

impl FramePeer for FrameLink {
    fn send_frame(&mut self, frame: &[u8]) -> Result<(u16, Response), ControllerError> {
        self.transact_frame(frame)
    }

    fn bytes_received(&self) -> u64 {
        self.stats().bytes_received
    }
}

impl<P: FramePeer> Link for P {
    fn exchange(&mut self, frame: &[u8]) -> Result<Reply, ControllerError> {
        let before = self.bytes_received();
        let (seq, response) = self.send_frame(frame)?;
        Ok(Reply {
            seq,
            response,
            bytes: self.bytes_received() - before,
            host_nanos: None,
        })
    }
}

/// An in-process controller behind the same frames the firmware reads and writes: requests are
/// checked and decoded as the firmware does (rejected frames counted), replies are encoded and
/// decoded again, so the bytes and the fault handling match the QEMU backend's.
pub struct InProcessLink<C: Controller> {
    controller: C,
    rejected: u32,
    scratch: Vec<u8>,
    out: Vec<u8>,
}

impl<C: Controller> InProcessLink<C> {
    /// Wraps `controller`.
    pub fn new(controller: C) -> Self {
        InProcessLink {
            controller,
            rejected: 0,
            scratch: vec![0; MAX_RAW],
            out: vec![0; MAX_FRAME],
        }
    }

    /// The wrapped controller.
    pub fn controller(&mut self) -> &mut C {
        &mut self.controller
    }
}

impl<C: Controller> Link for InProcessLink<C> {
    fn exchange(&mut self, frame: &[u8]) -> Result<Reply, ControllerError> {
        let body = frame.strip_suffix(&[0]).unwrap_or(frame);
        let mut host_nanos = None;
        let (seq, response) = match hil_link::decode::<Request<'_>>(body, &mut self.scratch) {
            Err(error) => {
                self.rejected += 1;
                let rejected_frames = self.rejected;
                (
                    REJECTED_SEQ,
                    Response::Rejected {
                        error,
                        rejected_frames,
                    },
                )
            }
            Ok((seq, Request::Sense(obs))) => match self.controller.sense(seq, &obs) {
                Ok(inf) => {
                    if let Cost::HostNanos(n) = inf.cost {
                        host_nanos = Some(n);
                    }
                    let too_large = || ControllerError::TooLarge("in-process reply");
                    let activity = Activity {
                        spikes: heapless::Vec::from_slice(&inf.spikes).map_err(|_| too_large())?,
                        sops: inf.sops,
                        ticks: 0,
                    };
                    let action =
                        heapless::Vec::from_slice(&inf.action_bits).map_err(|_| too_large())?;
                    (seq, Response::Actuate(Actuation { action, activity }))
                }
                Err(ControllerError::Firmware(e)) => (seq, Response::Error(e)),
                Err(e) => return Err(e),
            },
            Ok((seq, Request::Reset)) => match self.controller.reset(seq) {
                Ok(mut s) => {
                    s.rejected_frames = self.rejected;
                    (seq, Response::Status(s))
                }
                Err(ControllerError::Firmware(e)) => (seq, Response::Error(e)),
                Err(e) => return Err(e),
            },
            Ok((seq, Request::Status)) => match self.controller.status() {
                Ok(mut s) => {
                    s.rejected_frames = self.rejected;
                    (seq, Response::Status(s))
                }
                Err(ControllerError::Firmware(e)) => (seq, Response::Error(e)),
                Err(e) => return Err(e),
            },
            Ok(_) => {
                return Err(ControllerError::Unexpected(
                    "a request the in-process link does not serve (Status, Reset and Sense only)",
                ));
            }
        };
        let n = hil_link::encode(seq, &response, &mut self.out).map_err(ControllerError::Frame)?;
        let (seq, response) = hil_link::decode::<Response>(&self.out[..n - 1], &mut self.scratch)
            .map_err(ControllerError::Frame)?;
        Ok(Reply {
            seq,
            response,
            bytes: n as u64,
            host_nanos,
        })
    }
}

/// Converters, latency and faults of a run.
#[derive(Clone, Debug)]
pub struct HilConfig {
    /// The sensor ADC.
    pub adc: Adc,
    /// The actuator PWM stage.
    pub pwm: Pwm,
    /// Control periods between an observation and the application of its command.
    pub latency: usize,
    /// Injected faults.
    pub faults: FaultConfig,
}

impl HilConfig {
    /// The loop conditions beyond the converters.
    pub fn conditions(&self) -> LoopConditions {
        LoopConditions {
            latency: self.latency,
            faults: self.faults,
            ..LoopConditions::default()
        }
    }
}

/// One control period as the plant saw it.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    /// The command the controller computed from this step's observation (None: no valid reply).
    pub computed: Option<Vec<f32>>,
    /// The command applied to the plant in this step.
    pub applied: Vec<f32>,
    /// The step's reward.
    pub reward: f64,
}

/// The outcome of one episode.
#[derive(Clone, Debug, Default)]
pub struct Episode {
    /// Sum of rewards.
    pub ret: f64,
    /// Control periods.
    pub steps: usize,
    /// Inferences answered (steps minus dropped and rejected frames).
    pub inferences: u64,
    /// Sensor frames lost on the wire.
    pub dropped: u64,
    /// Sensor frames the controller rejected (checksum or framing).
    pub rejected: u64,
    /// Request bytes the plant sent, lost frames included.
    pub tx_bytes: u64,
    /// Reply bytes the plant received.
    pub rx_bytes: u64,
    /// Spikes per population summed over the inferences.
    pub spikes: Vec<u64>,
    /// Synaptic operations summed over the inferences.
    pub sops: u64,
    /// Core-clock ticks the controller measured, summed over the inferences (firmware
    /// backends; under QEMU ×[`crate::qemu::INSNS_PER_TICK`] = guest instructions).
    pub ticks: u64,
    /// Largest per-inference tick count (firmware backends).
    pub max_ticks: u64,
    /// Host nanoseconds summed over the inferences (in-process backend).
    pub host_nanos: u64,
    /// Every step, when recording was asked for.
    pub record: Vec<StepRecord>,
}

/// A plant and a controller link, run episode by episode.
pub struct Hil {
    link: Box<dyn Link>,
    config: HilConfig,
    seq: u16,
}

impl Hil {
    /// A loop over `link` with `config`.
    pub fn new(link: Box<dyn Link>, config: HilConfig) -> Result<Self, HilError> {
        config.conditions().validate()?;
        Ok(Hil {
            link,
            config,
            seq: 0,
        })
    }

    /// Replaces the converters, latency and faults for the episodes that follow.
    pub fn set_config(&mut self, config: HilConfig) -> Result<(), HilError> {
        config.conditions().validate()?;
        self.config = config;
        Ok(())
    }

    /// Sends one request without faults (control-plane messages are not subject to them).
    fn send(
        &mut self,
        frame: &mut Vec<u8>,
        seq: u16,
        req: &Request<'_>,
    ) -> Result<Reply, HilError> {
        frame.resize(MAX_FRAME, 0);
        let n = hil_link::encode(seq, req, frame)
            .map_err(|e| HilError::Controller(ControllerError::Frame(e)))?;
        frame.truncate(n);
        Ok(self.link.exchange(frame)?)
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        // REJECTED_SEQ is reserved for the controller's answers to unreadable frames.
        if self.seq == REJECTED_SEQ {
            self.seq = 0;
        }
        self.seq
    }

    /// Runs one episode from `env.reset(Some(seed))`; faults are seeded with `seed` too.
    pub fn episode(
        &mut self,
        env: &mut dyn Env,
        seed: u64,
        record: bool,
    ) -> Result<Episode, HilError> {
        if self.config.adc.channels() != env.obs_dim() {
            return Err(HilError::Config(format!(
                "{} observation ranges for {} observations of {}",
                self.config.adc.channels(),
                env.obs_dim(),
                env.name()
            )));
        }
        let act_dim = env.action_dim();
        let mut plant = PlantLoop::with(
            self.config.adc.clone(),
            self.config.pwm.clone(),
            &self.config.conditions(),
            seed,
        )?;
        let mut ep = Episode::default();
        let mut frame = vec![0u8; MAX_FRAME];
        let seq = self.next_seq();
        match self.send(&mut frame, seq, &Request::Reset)?.response {
            Response::Status(_) => {}
            Response::Error(e) => return Err(ControllerError::Firmware(e).into()),
            _ => return Err(HilError::Protocol("Reset not answered by Status")),
        }
        let mut obs = env.reset(Some(seed));
        loop {
            let sensed = plant.sense(&obs)?;
            let seq = self.next_seq();
            frame.resize(MAX_FRAME, 0);
            let n = hil_link::encode(seq, &Request::Sense(sensed.frame), &mut frame)
                .map_err(|e| HilError::Controller(ControllerError::Frame(e)))?;
            frame.truncate(n);
            ep.tx_bytes += n as u64;
            let computed = if sensed.fate == WireFate::Dropped {
                ep.dropped += 1;
                None
            } else {
                if let WireFate::Corrupted { draw, mask } = sensed.fate {
                    corrupt(&mut frame, draw, mask);
                }
                let reply = self.link.exchange(&frame)?;
                ep.rx_bytes += reply.bytes;
                match reply.response {
                    Response::Actuate(a) if reply.seq == seq => {
                        if a.action.len() != act_dim {
                            return Err(HilError::Protocol(
                                "actuator frame has the wrong number of actions",
                            ));
                        }
                        ep.inferences += 1;
                        ep.sops += a.activity.sops;
                        if ep.spikes.len() < a.activity.spikes.len() {
                            ep.spikes.resize(a.activity.spikes.len(), 0);
                        }
                        for (s, &x) in ep.spikes.iter_mut().zip(&a.activity.spikes) {
                            *s += x as u64;
                        }
                        ep.ticks += a.activity.ticks;
                        ep.max_ticks = ep.max_ticks.max(a.activity.ticks);
                        ep.host_nanos += reply.host_nanos.unwrap_or(0);
                        Some(plant.pwm().command(&a.action))
                    }
                    Response::Rejected { .. } => {
                        ep.rejected += 1;
                        None
                    }
                    Response::Error(e) => {
                        return Err(ControllerError::Firmware(e).into());
                    }
                    Response::Actuate(_) => {
                        return Err(HilError::Protocol(
                            "actuator frame answers another sensor frame",
                        ));
                    }
                    _ => return Err(HilError::Protocol("sensor frame not answered by Actuate")),
                }
            };
            let held = plant.actuate(computed.clone()).to_vec();
            let r = env.step(&held)?;
            ep.ret += r.reward;
            ep.steps += 1;
            if record {
                ep.record.push(StepRecord {
                    computed,
                    applied: held.clone(),
                    reward: r.reward,
                });
            }
            if r.done() {
                return Ok(ep);
            }
            obs = r.obs;
        }
    }
}
