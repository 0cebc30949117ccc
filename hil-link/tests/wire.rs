//! The serde-free codec of `hil_link::wire` is postcard's encoding, byte for byte, both ways.

use heapless::Vec;
use hil_link::adc::AdcError;
use hil_link::wire::{ObservationView, Reply, RequestView, Varints, parse_request, write_reply};
use hil_link::{
    Activity, Actuation, BenchReport, FirmwareError, FrameError, InferFault, MAX_OBS,
    MAX_OUTPUT_COUNTS, MAX_POPULATIONS, McuState, ModelFault, Observation, Propagation, Request,
    Response, Status, TickSource, UploadFault,
};
use proptest::prelude::*;

fn postcard_request(raw: &[u8]) -> Result<Request<'_>, FrameError> {
    let (msg, rest) = postcard::take_from_bytes::<Request>(raw).map_err(|_| FrameError::Decode)?;
    if rest.is_empty() {
        Ok(msg)
    } else {
        Err(FrameError::Trailing(rest.len() as u16))
    }
}

fn i32s(v: Varints<'_>) -> std::vec::Vec<i32> {
    assert_eq!(v.i32s().count(), v.len());
    v.i32s().collect()
}

/// The view and the serde value say the same.
fn same(view: &RequestView<'_>, req: &Request<'_>) -> bool {
    match (view, req) {
        (RequestView::Status, Request::Status) => true,
        (RequestView::Sense(ObservationView::Q16(v)), Request::Sense(Observation::Q16(o))) => {
            i32s(*v) == o.as_slice()
        }
        (
            RequestView::Sense(ObservationView::Adc {
                bits,
                full_scale,
                counts,
            }),
            Request::Sense(Observation::Adc {
                bits: b,
                full_scale: f,
                counts: c,
            }),
        ) => {
            (bits, full_scale) == (b, f)
                && counts.u16s().collect::<std::vec::Vec<_>>() == c.as_slice()
        }
        (RequestView::Bench { obs, kernel }, Request::Bench { obs: o, kernel: k }) => {
            i32s(*obs) == o.as_slice() && kernel == k
        }
        (RequestView::UploadBegin { len }, Request::UploadBegin { len: l }) => len == l,
        (
            RequestView::UploadChunk { offset, data },
            Request::UploadChunk { offset: o, data: d },
        ) => offset == o && data == d,
        (RequestView::UploadEnd { crc }, Request::UploadEnd { crc: c }) => crc == c,
        (RequestView::Reset, Request::Reset) => true,
        _ => false,
    }
}

/// Both decoders accept exactly the same bytes, with the same meaning or the same error.
fn agree(raw: &[u8]) -> Result<(), TestCaseError> {
    match (parse_request(raw), postcard_request(raw)) {
        (Ok(view), Ok(req)) => prop_assert!(same(&view, &req), "{view:?} vs {req:?}"),
        (Err(a), Err(b)) => prop_assert_eq!(a, b),
        (a, b) => prop_assert!(false, "{raw:?}: wire {a:?}, postcard {b:?}"),
    }
    Ok(())
}

fn obs_values(max: usize) -> impl Strategy<Value = Vec<i32, MAX_OBS>> {
    prop::collection::vec(any::<i32>(), 0..=max).prop_map(|v| Vec::from_slice(&v).unwrap())
}

fn request() -> impl Strategy<Value = Request<'static>> {
    let data: &'static [u8] = &[0, 1, 2, 0x80, 0xff, 0, 7];
    prop_oneof![
        Just(Request::Status),
        obs_values(MAX_OBS).prop_map(|v| Request::Sense(Observation::Q16(v))),
        (
            any::<u8>(),
            any::<i32>(),
            prop::collection::vec(any::<u16>(), 0..=MAX_OBS)
        )
            .prop_map(|(bits, full_scale, c)| Request::Sense(Observation::Adc {
                bits,
                full_scale,
                counts: Vec::from_slice(&c).unwrap(),
            })),
        (obs_values(40), any::<bool>()).prop_map(|(obs, d)| Request::Bench {
            obs,
            kernel: if d {
                Propagation::Dense
            } else {
                Propagation::Event
            },
        }),
        any::<u32>().prop_map(|len| Request::UploadBegin { len }),
        (any::<u32>(), 0..=data.len()).prop_map(move |(offset, n)| Request::UploadChunk {
            offset,
            data: &data[..n],
        }),
        any::<u32>().prop_map(|crc| Request::UploadEnd { crc }),
        Just(Request::Reset),
    ]
}

fn frame_error() -> impl Strategy<Value = FrameError> {
    prop_oneof![
        any::<u16>().prop_map(FrameError::TooShort),
        Just(FrameError::TooLong),
        Just(FrameError::Cobs),
        (any::<u32>(), any::<u32>())
            .prop_map(|(stored, computed)| FrameError::Checksum { stored, computed }),
        Just(FrameError::Decode),
        any::<u16>().prop_map(FrameError::Trailing),
    ]
}

fn infer_fault() -> impl Strategy<Value = InferFault> {
    prop_oneof![
        (any::<u16>(), any::<u16>())
            .prop_map(|(expected, got)| InferFault::ObservationLength { expected, got }),
        (any::<u16>(), any::<u16>())
            .prop_map(|(expected, got)| InferFault::ActionLength { expected, got }),
        any::<u16>().prop_map(InferFault::NonFiniteObservation),
        (any::<u32>(), any::<u32>())
            .prop_map(|(state_words, width)| InferFault::WorkspaceTooSmall { state_words, width }),
        Just(InferFault::NotQuantised),
        Just(InferFault::ArchitectureNotBuilt),
    ]
}

fn model_fault() -> impl Strategy<Value = ModelFault> {
    prop_oneof![
        (any::<u32>(), any::<u32>())
            .prop_map(|(needed, actual)| ModelFault::Truncated { needed, actual }),
        Just(ModelFault::BadMagic),
        any::<u16>().prop_map(ModelFault::UnsupportedVersion),
        any::<u16>().prop_map(ModelFault::ReservedNonZero),
        Just(ModelFault::HeaderDecode),
        any::<u32>().prop_map(ModelFault::TrailingBytes),
        (any::<u32>(), any::<u32>())
            .prop_map(|(stored, computed)| ModelFault::ChecksumMismatch { stored, computed }),
        Just(ModelFault::Misaligned),
        Just(ModelFault::InconsistentSizes),
        Just(ModelFault::NonFinite),
        Just(ModelFault::ParamOutOfRange),
        (any::<u8>(), any::<u8>())
            .prop_map(|(layer, shift)| ModelFault::ScaleOutOfRange { layer, shift }),
        infer_fault().prop_map(ModelFault::Unsupported),
    ]
}

fn firmware_error() -> impl Strategy<Value = FirmwareError> {
    let pair = || (any::<u32>(), any::<u32>());
    prop_oneof![
        model_fault().prop_map(FirmwareError::Model),
        infer_fault().prop_map(FirmwareError::Infer),
        prop_oneof![
            any::<u8>().prop_map(AdcError::Bits),
            any::<i32>().prop_map(AdcError::FullScale),
            (any::<u16>(), any::<u8>()).prop_map(|(count, bits)| AdcError::Count { count, bits }),
        ]
        .prop_map(FirmwareError::Adc),
        prop_oneof![
            pair().prop_map(|(len, capacity)| UploadFault::TooLarge { len, capacity }),
            pair().prop_map(|(expected, got)| UploadFault::OutOfOrder { expected, got }),
            pair().prop_map(|(expected, got)| UploadFault::Incomplete { expected, got }),
            pair().prop_map(|(expected, computed)| UploadFault::Crc { expected, computed }),
            Just(UploadFault::NotUploading),
            Just(UploadFault::Busy),
        ]
        .prop_map(FirmwareError::Upload),
    ]
}

fn status() -> impl Strategy<Value = Status> {
    (
        any::<u16>(),
        0..3u8,
        any::<(u16, u16)>(),
        any::<(u32, u32, u32, u32)>(),
        (any::<bool>(), any::<u32>()),
    )
        .prop_map(
            |(protocol, s, (obs_dim, act_dim), (crc, len, cap, rej), (dwt, core_hz))| Status {
                protocol,
                state: [McuState::Ready, McuState::Uploading, McuState::Faulted][s as usize],
                obs_dim,
                act_dim,
                model_crc: crc,
                model_len: len,
                upload_capacity: cap,
                rejected_frames: rej,
                tick_source: if dwt {
                    TickSource::CycleCounter
                } else {
                    TickSource::SysTick
                },
                core_hz,
            },
        )
}

fn activity() -> impl Strategy<Value = (Vec<i32, 32>, Activity)> {
    (
        prop::collection::vec(any::<i32>(), 0..=32),
        prop::collection::vec(any::<u32>(), 0..=MAX_POPULATIONS),
        any::<u64>(),
        any::<u64>(),
    )
        .prop_map(|(a, s, sops, ticks)| {
            (
                Vec::from_slice(&a).unwrap(),
                Activity {
                    spikes: Vec::from_slice(&s).unwrap(),
                    sops,
                    ticks,
                },
            )
        })
}

fn response() -> impl Strategy<Value = Response> {
    prop_oneof![
        status().prop_map(Response::Status),
        activity().prop_map(|(action, activity)| Response::Actuate(Actuation { action, activity })),
        (activity(), prop::collection::vec(any::<u8>(), 0..=300)).prop_map(
            |((action, activity), c)| Response::Bench(BenchReport {
                action,
                activity,
                output_counts: Vec::from_slice(&c).unwrap(),
            })
        ),
        any::<u32>().prop_map(|received| Response::UploadAck { received }),
        (frame_error(), any::<u32>()).prop_map(|(error, rejected_frames)| Response::Rejected {
            error,
            rejected_frames,
        }),
        firmware_error().prop_map(Response::Error),
    ]
}

fn reply(r: &Response) -> Reply<'_> {
    match r {
        Response::Status(s) => Reply::Status(*s),
        Response::Actuate(a) => Reply::Actuate {
            action: &a.action,
            spikes: &a.activity.spikes,
            sops: a.activity.sops,
            ticks: a.activity.ticks,
        },
        Response::Bench(b) => Reply::Bench {
            action: &b.action,
            spikes: &b.activity.spikes,
            sops: b.activity.sops,
            ticks: b.activity.ticks,
            output_counts: &b.output_counts,
        },
        Response::UploadAck { received } => Reply::UploadAck {
            received: *received,
        },
        Response::Rejected {
            error,
            rejected_frames,
        } => Reply::Rejected {
            error: *error,
            rejected_frames: *rejected_frames,
        },
        Response::Error(e) => Reply::Error(*e),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn replies_are_postcards_bytes(seq in any::<u16>(), r in response()) {
        let mut want = [0u8; 4096];
        want[..2].copy_from_slice(&seq.to_le_bytes());
        let n = 2 + postcard::to_slice(&r, &mut want[2..]).unwrap().len();
        let mut got = [0u8; 4096];
        let m = write_reply(seq, &reply(&r), &mut got).unwrap();
        prop_assert_eq!(&got[..m], &want[..n]);
        // One byte less room is refused, never truncated.
        prop_assert_eq!(write_reply(seq, &reply(&r), &mut got[..m - 1]), Err(FrameError::TooLong));
    }

    #[test]
    fn requests_decode_as_postcard_decodes_them(r in request()) {
        let mut buf = [0u8; 4096];
        let raw = postcard::to_slice(&r, &mut buf).unwrap();
        let view = parse_request(raw).unwrap();
        prop_assert!(same(&view, &r), "{view:?} vs {r:?}");
    }

    #[test]
    fn damaged_requests_are_refused_as_postcard_refuses_them(
        r in request(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..4),
        cut in any::<prop::sample::Index>(),
        extra in prop::collection::vec(any::<u8>(), 0..3),
    ) {
        let mut buf = [0u8; 4096];
        let mut raw = postcard::to_slice(&r, &mut buf).unwrap().to_vec();
        for (i, b) in &edits {
            let i = i.index(raw.len());
            raw[i] = *b;
        }
        agree(&raw)?;
        agree(&raw[..cut.index(raw.len() + 1)])?;
        raw.extend_from_slice(&extra);
        agree(&raw)?;
    }

    #[test]
    fn arbitrary_bytes_are_read_alike(raw in prop::collection::vec(any::<u8>(), 0..64)) {
        agree(&raw)?;
    }
}

#[test]
fn replies_too_wide_for_the_host_are_refused() {
    let counts = [0u8; MAX_OUTPUT_COUNTS + 1];
    let r = Reply::Bench {
        action: &[],
        spikes: &[],
        sops: 0,
        ticks: 0,
        output_counts: &counts,
    };
    assert_eq!(
        write_reply(0, &r, &mut [0u8; 4096]),
        Err(FrameError::TooLong)
    );
}

#[test]
fn capacities_hold_the_longest_messages() {
    use hil_link::wire::{reply_capacity, request_capacity};
    let (obs, act, pops, outs) = (11, 3, 4, 30);
    let big = [i32::MIN; 11];
    let mut buf = [0u8; 4096];
    let requests = [
        Request::Bench {
            obs: Vec::from_slice(&big).unwrap(),
            kernel: Propagation::Dense,
        },
        Request::Sense(Observation::Q16(Vec::from_slice(&big).unwrap())),
        Request::Sense(Observation::Adc {
            bits: 16,
            full_scale: i32::MIN,
            counts: Vec::from_slice(&[u16::MAX; 11]).unwrap(),
        }),
        Request::UploadEnd { crc: u32::MAX },
    ];
    for r in &requests {
        assert!(2 + postcard::to_slice(r, &mut buf).unwrap().len() <= request_capacity(obs));
    }
    let (spikes, counts) = ([u32::MAX; 4], [u8::MAX; 30]);
    let replies = [
        Reply::Bench {
            action: &[i32::MIN; 3],
            spikes: &spikes,
            sops: u64::MAX,
            ticks: u64::MAX,
            output_counts: &counts,
        },
        Reply::Status(Status {
            protocol: u16::MAX,
            state: McuState::Faulted,
            obs_dim: u16::MAX,
            act_dim: u16::MAX,
            model_crc: u32::MAX,
            model_len: u32::MAX,
            upload_capacity: u32::MAX,
            rejected_frames: u32::MAX,
            tick_source: TickSource::CycleCounter,
            core_hz: u32::MAX,
        }),
        Reply::Error(FirmwareError::Model(ModelFault::Unsupported(
            InferFault::WorkspaceTooSmall {
                state_words: u32::MAX,
                width: u32::MAX,
            },
        ))),
        Reply::Rejected {
            error: FrameError::Checksum {
                stored: u32::MAX,
                computed: u32::MAX,
            },
            rejected_frames: u32::MAX,
        },
    ];
    for r in &replies {
        let cap = reply_capacity(act, pops, outs);
        assert!(write_reply(0, r, &mut buf[..cap]).is_ok(), "{r:?}");
    }
}
