//! The request loop: load a model, then answer every hil-link request with one response.

use crate::ticks;
use crate::transport::Transport;
use heapless::Vec;
use hil_link::{
    Activity, Actuation, BenchReport, FirmwareError, FrameError, FrameReader, InferFault,
    KernelChoice, MAX_OBS, McuState, ModelFault, Observation, PROTOCOL_VERSION, REJECTED_SEQ,
    Request, Response, Scanned, Status, UploadFault,
};
use snn_core::model::MAX_ACT;
use snn_core::{Counters, FixedActor, FixedPath, Kernel, Model, Q16, Workspace, crc32};

/// The caller's workspace, of any capacity (inference refuses models that do not fit).
type Ws<const S: usize, const W: usize> = Workspace<FixedPath, S, W>;

/// Frames in and out over a [`Transport`], counting the ones that were rejected.
///
/// Frames up to `F` bytes are accepted and sent (longer ones are rejected as too long); the
/// transport is read `R` bytes at a time.
pub struct Link<T: Transport, const F: usize, const R: usize> {
    transport: T,
    reader: FrameReader<F>,
    rx: [u8; R],
    rx_pos: usize,
    rx_len: usize,
    tx: [u8; F],
    rejected: u32,
}

impl<T: Transport, const F: usize, const R: usize> Link<T, F, R> {
    /// A link over `transport`.
    pub fn new(transport: T) -> Self {
        Link {
            transport,
            reader: FrameReader::new(),
            rx: [0; R],
            rx_pos: 0,
            rx_len: 0,
            tx: [0; F],
            rejected: 0,
        }
    }

    /// Sends `resp` with sequence number `seq`.
    pub fn send(&mut self, seq: u16, resp: &Response) -> Result<(), T::Error> {
        match hil_link::encode(seq, resp, &mut self.tx) {
            Ok(n) => self.transport.write_all(&self.tx[..n]),
            // Responses are bounded by the protocol's capacities; a frame that still does not
            // fit is dropped rather than sent truncated, and the host's timeout reports it.
            Err(_) => Ok(()),
        }
    }

    /// Blocks until a frame ends; `None` if it was corrupt (and already answered `Rejected`).
    pub fn recv<'s>(
        &mut self,
        scratch: &'s mut [u8],
    ) -> Result<Option<(u16, Request<'s>)>, T::Error> {
        loop {
            if self.rx_pos == self.rx_len {
                self.rx_len = self.transport.read(&mut self.rx)?;
                self.rx_pos = 0;
            }
            let byte = self.rx[self.rx_pos];
            self.rx_pos += 1;
            let error = match self.reader.push(byte) {
                Scanned::Pending => continue,
                Scanned::Overflow => FrameError::TooLong,
                Scanned::Frame(_) => match hil_link::decode(self.reader.frame(), scratch) {
                    Ok(request) => return Ok(Some(request)),
                    Err(e) => e,
                },
            };
            self.reject(error)?;
            return Ok(None);
        }
    }

    fn reject(&mut self, error: FrameError) -> Result<(), T::Error> {
        self.rejected = self.rejected.saturating_add(1);
        let rejected_frames = self.rejected;
        self.send(
            REJECTED_SEQ,
            &Response::Rejected {
                error,
                rejected_frames,
            },
        )
    }
}

/// Where the current model file lives.
#[derive(Clone, Copy)]
enum Source {
    /// Embedded in flash at build time.
    Builtin,
    /// The first `n` bytes of the upload buffer.
    Uploaded(usize),
}

/// Serves requests until the link fails, returning that error.
pub fn run<T: Transport, const F: usize, const R: usize, const S: usize, const W: usize>(
    link: &mut Link<T, F, R>,
    builtin: &'static [u8],
    upload: &mut [u8],
    ws: &mut Ws<S, W>,
) -> T::Error {
    // A frame's payload is never longer than the frame.
    let mut scratch = [0u8; F];
    let mut source = Source::Builtin;
    // The UploadEnd whose answer is the outcome of loading the new model.
    let mut pending: Option<u16> = None;
    loop {
        let bytes: &[u8] = match source {
            Source::Builtin => builtin,
            Source::Uploaded(n) => &upload[..n],
        };
        let next = match hil_link::load_model(bytes) {
            Ok(model) => serve(link, &model, bytes, upload.len(), ws, &mut scratch, pending),
            Err(fault) => return faulted(link, fault, &mut scratch, pending),
        };
        let len = match next {
            Ok(len) => len,
            Err(e) => return e,
        };
        match receive(link, upload, len, &mut scratch) {
            Ok(Received::Complete { seq, len }) => {
                source = Source::Uploaded(len);
                pending = Some(seq);
            }
            // The old model may be half overwritten, so a failed transfer falls back to flash.
            Ok(Received::Aborted) => {
                source = Source::Builtin;
                pending = None;
            }
            Err(e) => return e,
        }
    }
}

fn status(
    link_rejected: u32,
    state: McuState,
    model: Option<(&Model<'_>, &[u8])>,
    cap: usize,
) -> Status {
    let (obs_dim, act_dim, model_crc, model_len) = match model {
        Some((m, bytes)) => (
            m.header.obs_dim,
            m.header.act_dim,
            hil_link::model_crc(bytes),
            bytes.len() as u32,
        ),
        None => (0, 0, 0, 0),
    };
    Status {
        protocol: PROTOCOL_VERSION,
        state,
        obs_dim,
        act_dim,
        model_crc,
        model_len,
        upload_capacity: cap as u32,
        rejected_frames: link_rejected,
    }
}

/// Answers requests with `model` until an upload starts; returns its announced length.
fn serve<T: Transport, const F: usize, const R: usize, const S: usize, const W: usize>(
    link: &mut Link<T, F, R>,
    model: &Model<'_>,
    bytes: &[u8],
    cap: usize,
    ws: &mut Ws<S, W>,
    scratch: &mut [u8],
    pending: Option<u16>,
) -> Result<u32, T::Error> {
    // load() already checked this; a second failure cannot happen, but is not a panic.
    let Ok(event) = FixedActor::new(model) else {
        return Err(faulted(
            link,
            ModelFault::Unsupported(InferFault::NotQuantised),
            scratch,
            pending,
        ));
    };
    let dense = event.clone().with_kernel(Kernel::Dense);
    if let Some(seq) = pending {
        let st = status(link.rejected, McuState::Ready, Some((model, bytes)), cap);
        link.send(seq, &Response::Status(st))?;
    }
    loop {
        let Some((seq, req)) = link.recv(scratch)? else {
            continue;
        };
        let resp = match req {
            Request::Status => Response::Status(status(
                link.rejected,
                McuState::Ready,
                Some((model, bytes)),
                cap,
            )),
            Request::Sense(obs) => match sense(&event, ws, &obs) {
                Ok((action, activity)) => Response::Actuate(Actuation { action, activity }),
                Err(e) => Response::Error(e),
            },
            Request::Bench { obs, kernel } => {
                let actor = match kernel {
                    KernelChoice::Event => &event,
                    KernelChoice::Dense => &dense,
                };
                match infer(actor, ws, &obs) {
                    Ok((action, activity)) => {
                        let n = model.header.output_neurons();
                        let output_counts =
                            Vec::from_slice(&ws.output_counts()[..n]).unwrap_or_default();
                        Response::Bench(BenchReport {
                            action,
                            activity,
                            output_counts,
                        })
                    }
                    Err(e) => Response::Error(e),
                }
            }
            Request::UploadBegin { len } => {
                // Capacity 0 (the embedded-only build) refuses even an empty upload.
                if len as usize > cap || cap == 0 {
                    Response::Error(FirmwareError::Upload(UploadFault::TooLarge {
                        len,
                        capacity: cap as u32,
                    }))
                } else {
                    link.send(seq, &Response::UploadAck { received: 0 })?;
                    return Ok(len);
                }
            }
            Request::UploadChunk { .. } | Request::UploadEnd { .. } => {
                Response::Error(FirmwareError::Upload(UploadFault::NotUploading))
            }
        };
        link.send(seq, &resp)?;
    }
}

type Inferred = (Vec<i32, MAX_ACT>, Activity);

fn sense<const S: usize, const W: usize>(
    actor: &FixedActor<'_, '_>,
    ws: &mut Ws<S, W>,
    obs: &Observation,
) -> Result<Inferred, FirmwareError> {
    let mut bits = Vec::<i32, MAX_OBS>::new();
    obs.to_q16(&mut bits).map_err(FirmwareError::Adc)?;
    infer(actor, ws, &bits)
}

/// One inference timed with SysTick; only `infer` itself sits between the two readings.
fn infer<const S: usize, const W: usize>(
    actor: &FixedActor<'_, '_>,
    ws: &mut Ws<S, W>,
    obs_bits: &[i32],
) -> Result<Inferred, FirmwareError> {
    let mut obs = [Q16::ZERO; MAX_OBS];
    let obs = &mut obs[..obs_bits.len()];
    for (q, &b) in obs.iter_mut().zip(obs_bits) {
        *q = Q16::from_bits(b);
    }
    let act_dim = actor.model().header.act_dim as usize;
    let mut action = [Q16::ZERO; MAX_ACT];
    let mut counters = Counters::default();
    let start = ticks::now();
    let result = actor.infer(ws, obs, &mut action[..act_dim], &mut counters);
    let ticks = ticks::now() - start;
    result.map_err(|e| FirmwareError::Infer(InferFault::from(&e)))?;
    let action = action[..act_dim].iter().map(|q| q.to_bits()).collect();
    let spikes = counters.spikes[..counters.populations]
        .iter()
        .copied()
        .collect();
    Ok((
        action,
        Activity {
            spikes,
            sops: counters.sops,
            ticks,
        },
    ))
}

/// Outcome of an upload.
enum Received {
    /// All bytes arrived with the right CRC; `seq` is the UploadEnd to answer.
    Complete {
        /// Sequence number of the UploadEnd.
        seq: u16,
        /// File length.
        len: usize,
    },
    /// The transfer failed and was answered with an error.
    Aborted,
}

/// Receives `len` model bytes into `upload` (already acknowledged by the caller).
fn receive<T: Transport, const F: usize, const R: usize>(
    link: &mut Link<T, F, R>,
    upload: &mut [u8],
    len: u32,
    scratch: &mut [u8],
) -> Result<Received, T::Error> {
    let mut len = len as usize;
    let mut got = 0usize;
    loop {
        let Some((seq, req)) = link.recv(scratch)? else {
            continue;
        };
        let fault = match req {
            Request::UploadChunk { offset, data } => {
                let end = got + data.len();
                if offset as usize != got || end > len {
                    UploadFault::OutOfOrder {
                        expected: got as u32,
                        got: offset,
                    }
                } else {
                    upload[got..end].copy_from_slice(data);
                    got = end;
                    link.send(
                        seq,
                        &Response::UploadAck {
                            received: got as u32,
                        },
                    )?;
                    continue;
                }
            }
            Request::UploadEnd { crc } => {
                let computed = crc32(&upload[..got]);
                if got != len {
                    UploadFault::Incomplete {
                        expected: len as u32,
                        got: got as u32,
                    }
                } else if computed != crc {
                    UploadFault::Crc {
                        expected: crc,
                        computed,
                    }
                } else {
                    return Ok(Received::Complete { seq, len });
                }
            }
            Request::UploadBegin { len: new } if new as usize <= upload.len() => {
                (len, got) = (new as usize, 0);
                link.send(seq, &Response::UploadAck { received: 0 })?;
                continue;
            }
            Request::UploadBegin { len: new } => UploadFault::TooLarge {
                len: new,
                capacity: upload.len() as u32,
            },
            Request::Status => {
                let st = status(link.rejected, McuState::Uploading, None, upload.len());
                link.send(seq, &Response::Status(st))?;
                continue;
            }
            Request::Sense(_) | Request::Bench { .. } => {
                link.send(
                    seq,
                    &Response::Error(FirmwareError::Upload(UploadFault::Busy)),
                )?;
                continue;
            }
        };
        link.send(seq, &Response::Error(FirmwareError::Upload(fault)))?;
        return Ok(Received::Aborted);
    }
}

/// The model was rejected: from now on every request gets this error and nothing else.
fn faulted<T: Transport, const F: usize, const R: usize>(
    link: &mut Link<T, F, R>,
    fault: ModelFault,
    scratch: &mut [u8],
    pending: Option<u16>,
) -> T::Error {
    let resp = Response::Error(FirmwareError::Model(fault));
    if let Some(seq) = pending
        && let Err(e) = link.send(seq, &resp)
    {
        return e;
    }
    loop {
        let seq = match link.recv(scratch) {
            Ok(Some((seq, _))) => seq,
            Ok(None) => continue,
            Err(e) => return e,
        };
        if let Err(e) = link.send(seq, &resp) {
            return e;
        }
    }
}
