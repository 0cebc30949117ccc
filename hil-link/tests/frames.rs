//! Frame round trips, typed rejections, and the properties the link relies on.

use heapless::Vec;
use hil_link::{
    Activity, Actuation, FrameError, FrameReader, MAX_FRAME, MAX_RAW, Observation, Propagation,
    Request, Response, Scanned, decode, encode,
};
use proptest::prelude::*;

fn encoded<T: serde::Serialize>(seq: u16, msg: &T) -> std::vec::Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(seq, msg, &mut out).unwrap();
    out[..n].to_vec()
}

fn sense(bits: &[i32]) -> Request<'static> {
    Request::Sense(Observation::Q16(Vec::from_slice(bits).unwrap()))
}

#[test]
fn requests_and_responses_round_trip() {
    let data = [0u8, 1, 2, 0, 255];
    let requests = [
        Request::Status,
        sense(&[0, -1, i32::MAX, i32::MIN]),
        Request::Bench {
            obs: Vec::from_slice(&[5, 6]).unwrap(),
            kernel: Propagation::Dense,
        },
        Request::UploadBegin { len: 123_456 },
        Request::UploadChunk {
            offset: 7,
            data: &data,
        },
        Request::UploadEnd { crc: 0xdead_beef },
        Request::Reset,
    ];
    for (i, r) in requests.iter().enumerate() {
        let frame = encoded(i as u16, r);
        assert_eq!(*frame.last().unwrap(), 0);
        assert!(!frame[..frame.len() - 1].contains(&0));
        let mut scratch = [0u8; MAX_RAW + 16];
        let (seq, back): (u16, Request) = decode(&frame[..frame.len() - 1], &mut scratch).unwrap();
        assert_eq!((seq, &back), (i as u16, r));
    }
    let resp = Response::Actuate(Actuation {
        action: Vec::from_slice(&[1, -2, 3]).unwrap(),
        activity: Activity {
            spikes: Vec::from_slice(&[10, 20]).unwrap(),
            sops: 99,
            ticks: 1 << 40,
        },
    });
    let frame = encoded(9, &resp);
    let mut scratch = [0u8; MAX_RAW + 16];
    let (seq, back): (u16, Response) = decode(&frame[..frame.len() - 1], &mut scratch).unwrap();
    assert_eq!((seq, back), (9, resp));
}

#[test]
fn corrupt_frames_give_typed_errors() {
    let frame = encoded(3, &sense(&[1, 2, 3]));
    let body = &frame[..frame.len() - 1];
    let mut scratch = [0u8; MAX_RAW];
    let mut flipped = body.to_vec();
    flipped[2] ^= 0x40;
    assert!(matches!(
        decode::<Request>(&flipped, &mut scratch),
        Err(FrameError::Checksum { .. })
    ));
    assert_eq!(
        decode::<Request>(&body[..4], &mut scratch),
        Err(FrameError::TooShort(4))
    );
    let mut zero = body.to_vec();
    zero[3] = 0;
    assert_eq!(
        decode::<Request>(&zero, &mut scratch),
        Err(FrameError::Cobs)
    );
    // A valid frame of another message type fails in postcard, after the checksum passed.
    let other = encoded(3, &(0xffu8, 0xffu8, 0xffu8));
    assert_eq!(
        decode::<Request>(&other[..other.len() - 1], &mut scratch),
        Err(FrameError::Decode)
    );
    let long = encoded(3, &(0u8, 7u8));
    assert_eq!(
        decode::<u8>(&long[..long.len() - 1], &mut scratch),
        Err(FrameError::Trailing(1))
    );
    let mut tiny = [0u8; 4];
    assert_eq!(
        decode::<Request>(body, &mut tiny),
        Err(FrameError::Cobs),
        "a scratch buffer that is too small is an error, not a panic"
    );
}

#[test]
fn oversized_messages_are_refused_on_encode() {
    let data = [1u8; MAX_RAW];
    let mut out = [0u8; MAX_FRAME];
    assert_eq!(
        encode(
            0,
            &Request::UploadChunk {
                offset: 0,
                data: &data
            },
            &mut out
        ),
        Err(FrameError::TooLong)
    );
    let mut small = [0u8; 8];
    assert_eq!(
        encode(0, &sense(&[1, 2, 3]), &mut small),
        Err(FrameError::TooLong)
    );
}

#[test]
fn reader_splits_a_stream_and_resynchronises() {
    let a = encoded(1, &Request::Status);
    let b = encoded(2, &sense(&[4]));
    let mut stream = vec![0, 0];
    stream.extend_from_slice(&[9u8; 40]);
    stream.push(0);
    stream.extend_from_slice(&a);
    stream.extend_from_slice(&b);
    let mut reader = FrameReader::<32>::new();
    let mut seen = std::vec::Vec::new();
    for &byte in &stream {
        match reader.push(byte) {
            Scanned::Pending => {}
            Scanned::Overflow => seen.push(None),
            Scanned::Frame(n) => {
                assert_eq!(reader.frame().len(), n);
                let mut scratch = [0u8; 64];
                let (seq, _): (u16, Request) = decode(reader.frame(), &mut scratch).unwrap();
                seen.push(Some(seq));
            }
        }
    }
    assert_eq!(seen, [None, Some(1), Some(2)]);
}

fn any_request() -> impl Strategy<Value = (u16, std::vec::Vec<i32>, std::vec::Vec<u8>, bool)> {
    (
        any::<u16>(),
        proptest::collection::vec(any::<i32>(), 0..hil_link::MAX_OBS),
        proptest::collection::vec(any::<u8>(), 0..hil_link::MAX_CHUNK),
        any::<bool>(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..3000)) {
        let mut scratch = [0u8; MAX_RAW];
        let _ = decode::<Request>(&bytes, &mut scratch);
        let _ = decode::<Response>(&bytes, &mut scratch);
        let mut reader = FrameReader::<MAX_FRAME>::new();
        for &b in &bytes {
            if let Scanned::Frame(_) = reader.push(b) {
                let _ = decode::<Request>(reader.frame(), &mut scratch);
            }
        }
    }

    #[test]
    fn one_changed_byte_is_always_rejected(
        (seq, obs, data, chunk) in any_request(),
        at in any::<prop::sample::Index>(),
        xor in 1u8..=255,
    ) {
        let msg = if chunk {
            Request::UploadChunk { offset: seq as u32, data: &data }
        } else {
            Request::Sense(Observation::Q16(Vec::from_slice(&obs).unwrap()))
        };
        let frame = encoded(seq, &msg);
        let body = &frame[..frame.len() - 1];
        let mut bad = body.to_vec();
        bad[at.index(body.len())] ^= xor;
        let mut scratch = [0u8; MAX_RAW];
        prop_assert!(decode::<Request>(&bad, &mut scratch).is_err());
        let (s, back): (u16, Request) = decode(body, &mut scratch).unwrap();
        prop_assert_eq!((s, back), (seq, msg));
    }
}
