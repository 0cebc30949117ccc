//! The request loop: load a model, then answer every hil-link request with one response.
//!
//! Requests are read and replies written with `hil_link::wire` (postcard's bytes without serde):
//! observation values stay in the frame buffer until they are converted into the actor's own.

use crate::clock;
use crate::transport::Transport;
use hil_firmware_actor::{ACT, HISTORY, OBS, POPULATIONS, Ws};
use hil_link::wire::{ObservationView, Reply, RequestView, Varints, decode_request, encode_reply};
use hil_link::{
    ControlState, FirmwareError, FrameError, FrameReader, InferFault, McuState, ModelFault,
    PROTOCOL_VERSION, REJECTED_SEQ, Scanned, Status, UploadFault,
};
#[cfg(not(feature = "embedded-only"))]
use snn_core::crc32;
use snn_core::{Counters, FixedActor, Model, Propagation, Q16};

/// Whether this build runs models with a command history (an embedded-only build of a model
/// without one leaves that code out, as it does the architectures its model does not use).
const KEEPS_HISTORY: bool = HISTORY != 0;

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
    raw: [u8; F],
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
            raw: [0; F],
            tx: [0; F],
            rejected: 0,
        }
    }

    /// Sends `resp` with sequence number `seq`.
    pub fn send(&mut self, seq: u16, resp: &Reply<'_>) -> Result<(), T::Error> {
        match encode_reply(seq, resp, &mut self.raw, &mut self.tx) {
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
    ) -> Result<Option<(u16, RequestView<'s>)>, T::Error> {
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
                Scanned::Frame(_) => match decode_request(self.reader.frame(), scratch) {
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
            &Reply::Rejected {
                error,
                rejected_frames,
            },
        )
    }
}

/// Where the current model file lives.
#[cfg(not(feature = "embedded-only"))]
#[derive(Clone, Copy)]
enum Source {
    /// Embedded in flash at build time.
    Builtin,
    /// The first `n` bytes of the upload buffer.
    Uploaded(usize),
}

/// Serves `model`, compiled into the firmware from the file `bytes`, until the link fails and
/// returns that error: with no upload buffer every upload is refused, so nothing else ends it.
#[cfg(feature = "embedded-only")]
pub fn run_compiled<T: Transport, const F: usize, const R: usize>(
    link: &mut Link<T, F, R>,
    model: &Model<'_>,
    bytes: &'static [u8],
    ws: &mut Ws,
) -> T::Error {
    let mut scratch = [0u8; F];
    loop {
        if let Err(e) = serve(link, model, bytes, 0, ws, &mut scratch, None) {
            return e;
        }
    }
}

/// Serves requests until the link fails, returning that error.
#[cfg(not(feature = "embedded-only"))]
pub fn run<T: Transport, const F: usize, const R: usize>(
    link: &mut Link<T, F, R>,
    builtin: &'static [u8],
    upload: &mut [u8],
    ws: &mut Ws,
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
        // The plant sends the sensor values; the controller appends its command history itself.
        Some((m, bytes)) => (
            m.sensor_dim() as u16,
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
        tick_source: clock::source(),
        core_hz: clock::core_hz(),
    }
}

/// Answers requests with `model` until an upload starts; returns its announced length.
fn serve<T: Transport, const F: usize, const R: usize>(
    link: &mut Link<T, F, R>,
    model: &Model<'_>,
    bytes: &[u8],
    cap: usize,
    ws: &mut Ws,
    scratch: &mut [u8],
    pending: Option<u16>,
) -> Result<u32, T::Error> {
    // load_model (or build.rs, for a compiled-in model) already checked this; a second failure
    // cannot happen, but is not a panic.
    let Ok(mut actor) = FixedActor::new(model) else {
        return Err(faulted(
            link,
            ModelFault::Unsupported(InferFault::NotQuantised),
            scratch,
            pending,
        ));
    };
    if let Some(seq) = pending {
        let st = status(link.rejected, McuState::Ready, Some((model, bytes)), cap);
        link.send(seq, &Reply::Status(st))?;
    }
    let mut values = [Q16::ZERO; OBS];
    let mut control = ControlState::<HISTORY, ACT>::new(model);
    let mut inferred;
    loop {
        let Some((seq, req)) = link.recv(scratch)? else {
            continue;
        };
        let resp = match req {
            RequestView::Status => Reply::Status(status(
                link.rejected,
                McuState::Ready,
                Some((model, bytes)),
                cap,
            )),
            RequestView::Reset => {
                if KEEPS_HISTORY {
                    control.reset(seq);
                }
                Reply::Status(status(
                    link.rejected,
                    McuState::Ready,
                    Some((model, bytes)),
                    cap,
                ))
            }
            RequestView::Sense(obs) => {
                actor = actor.with_kernel(Propagation::Event);
                inferred = observation(obs, &mut values)
                    .and_then(|n| match KEEPS_HISTORY {
                        true => control
                            .input(seq, &mut values, n)
                            .map_err(FirmwareError::Infer),
                        // Without history the input is the sensor frame and snn-core checks it.
                        false => Ok(n),
                    })
                    .and_then(|n| infer(&actor, ws, &values, n));
                if KEEPS_HISTORY && let Ok(i) = &inferred {
                    control.issued(&i.action_q16());
                }
                match &inferred {
                    Ok(i) => Reply::Actuate {
                        action: i.action(),
                        spikes: i.spikes(),
                        sops: i.sops,
                        ticks: i.ticks,
                    },
                    Err(e) => Reply::Error(*e),
                }
            }
            RequestView::Bench { obs, kernel } => {
                // One actor switched between kernels: a second copy would double its stack.
                actor = actor.with_kernel(kernel);
                let n = q16(obs, &mut values);
                inferred = infer(&actor, ws, &values, n);
                match &inferred {
                    Ok(i) => Reply::Bench {
                        action: i.action(),
                        spikes: i.spikes(),
                        sops: i.sops,
                        ticks: i.ticks,
                        output_counts: &ws.output_counts()[..model.header.output_neurons()],
                    },
                    Err(e) => Reply::Error(*e),
                }
            }
            RequestView::UploadBegin { len } => {
                // Capacity 0 (the embedded-only build) refuses even an empty upload.
                if len as usize > cap || cap == 0 {
                    Reply::Error(FirmwareError::Upload(UploadFault::TooLarge {
                        len,
                        capacity: cap as u32,
                    }))
                } else {
                    link.send(seq, &Reply::UploadAck { received: 0 })?;
                    return Ok(len);
                }
            }
            RequestView::UploadChunk { .. } | RequestView::UploadEnd { .. } => {
                Reply::Error(FirmwareError::Upload(UploadFault::NotUploading))
            }
        };
        link.send(seq, &resp)?;
    }
}

/// The result of one inference, in the firmware's own buffers.
struct Inferred {
    action: [i32; ACT],
    act_dim: usize,
    spikes: [u32; POPULATIONS],
    populations: usize,
    sops: u64,
    ticks: u64,
}

impl Inferred {
    fn action(&self) -> &[i32] {
        &self.action[..self.act_dim]
    }

    fn action_q16(&self) -> [Q16; ACT] {
        self.action.map(Q16::from_bits)
    }

    fn spikes(&self) -> &[u32] {
        &self.spikes[..self.populations]
    }
}

/// Copies Q15.16 bits into `out`, as many as fit; returns how many the request carried.
fn q16(values: Varints<'_>, out: &mut [Q16; OBS]) -> usize {
    for (q, b) in out.iter_mut().zip(values.i32s()) {
        *q = Q16::from_bits(b);
    }
    values.len()
}

/// The observation as Q15.16 in `out` (as many values as fit) and how many the request carried;
/// ADC counts are converted, and the first count that does not convert is the error.
fn observation(obs: ObservationView<'_>, out: &mut [Q16; OBS]) -> Result<usize, FirmwareError> {
    match obs {
        ObservationView::Q16(values) => Ok(q16(values, out)),
        ObservationView::Adc {
            bits,
            full_scale,
            counts,
        } => {
            for (i, c) in counts.u16s().enumerate() {
                let b = hil_link::adc::to_q16(c, bits, full_scale).map_err(FirmwareError::Adc)?;
                if let Some(q) = out.get_mut(i) {
                    *q = Q16::from_bits(b);
                }
            }
            Ok(counts.len())
        }
    }
}

/// One inference on the first `n` values of `obs`, timed with SysTick; only the inference itself
/// sits between the two readings.
fn infer(
    actor: &FixedActor<'_, '_>,
    ws: &mut Ws,
    obs: &[Q16; OBS],
    n: usize,
) -> Result<Inferred, FirmwareError> {
    let h = &actor.model().header;
    // More values than the buffer holds is more than the model takes: snn-core's own error.
    let Some(obs) = obs.get(..n) else {
        return Err(FirmwareError::Infer(InferFault::ObservationLength {
            expected: h.obs_dim,
            got: n as u16,
        }));
    };
    let act_dim = h.act_dim as usize;
    let mut action = [Q16::ZERO; ACT];
    let mut counters = Counters::default();
    let start = clock::now();
    let result = hil_firmware_actor::infer(actor, ws, obs, &mut action[..act_dim], &mut counters);
    let ticks = start.elapsed();
    result.map_err(|e| FirmwareError::Infer(InferFault::from(&e)))?;
    let mut out = Inferred {
        action: [0; ACT],
        act_dim,
        spikes: [0; POPULATIONS],
        populations: counters.populations,
        sops: counters.sops,
        ticks,
    };
    for (o, q) in out.action.iter_mut().zip(&action) {
        *o = q.to_bits();
    }
    out.spikes[..counters.populations].copy_from_slice(&counters.spikes[..counters.populations]);
    Ok(out)
}

/// Outcome of an upload.
#[cfg(not(feature = "embedded-only"))]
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
#[cfg(not(feature = "embedded-only"))]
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
            RequestView::UploadChunk { offset, data } => {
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
                        &Reply::UploadAck {
                            received: got as u32,
                        },
                    )?;
                    continue;
                }
            }
            RequestView::UploadEnd { crc } => {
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
            RequestView::UploadBegin { len: new } if new as usize <= upload.len() => {
                (len, got) = (new as usize, 0);
                link.send(seq, &Reply::UploadAck { received: 0 })?;
                continue;
            }
            RequestView::UploadBegin { len: new } => UploadFault::TooLarge {
                len: new,
                capacity: upload.len() as u32,
            },
            RequestView::Status => {
                let st = status(link.rejected, McuState::Uploading, None, upload.len());
                link.send(seq, &Reply::Status(st))?;
                continue;
            }
            RequestView::Sense(_) | RequestView::Bench { .. } | RequestView::Reset => {
                link.send(seq, &Reply::Error(FirmwareError::Upload(UploadFault::Busy)))?;
                continue;
            }
        };
        link.send(seq, &Reply::Error(FirmwareError::Upload(fault)))?;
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
    let resp = Reply::Error(FirmwareError::Model(fault));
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
