//! Model file: write/read round trip, every rejection, and robustness against arbitrary bytes.

mod common;

use common::random_spec;
use proptest::prelude::*;
use snn_core::model::{FORMAT_VERSION, PREAMBLE_LEN};
use snn_core::{AlignedBuf, ModelError, ModelSpec, NeuronKind, WeightFormat, crc32};

fn small(kind: NeuronKind) -> ModelSpec {
    random_spec(7, kind, 3, 2, &[12, 8], 1.5)
}

/// Recomputes the CRC after a deliberate edit, so the semantic checks behind it are reached.
fn reseal(bytes: &mut [u8]) {
    let crc = crc32(&bytes[PREAMBLE_LEN..]);
    bytes[12..16].copy_from_slice(&crc.to_le_bytes());
}

fn load(bytes: &[u8]) -> Result<(), ModelError> {
    AlignedBuf::new(bytes).model().map(|_| ())
}

#[test]
fn round_trip_is_exact_for_f32_and_dequantises_exactly() {
    for kind in [NeuronKind::Lif, NeuronKind::Clif, NeuronKind::Dn] {
        let spec = small(kind);
        let buf = AlignedBuf::new(&spec.to_bytes(WeightFormat::F32).unwrap());
        assert_eq!(ModelSpec::from_model(&buf.model().unwrap()), spec);
        for format in [WeightFormat::I16, WeightFormat::I8] {
            let buf = AlignedBuf::new(&spec.to_bytes(format).unwrap());
            let model = buf.model().unwrap();
            let back = ModelSpec::from_model(&model);
            let qmax = if format == WeightFormat::I16 {
                32767.0
            } else {
                127.0
            };
            for (l, (a, b)) in spec.layers.iter().zip(&back.layers).enumerate() {
                let max_abs = a.weights.iter().fold(0f32, |m, w| m.max(w.abs()));
                // Round to nearest at the chosen scale: error ≤ half a step = max|w| / qmax.
                let step = max_abs / qmax;
                let worst = a
                    .weights
                    .iter()
                    .zip(&b.weights)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0f32, f32::max);
                assert!(worst <= step, "layer {l} {format:?}: {worst} > {step}");
                assert_eq!(a.bias, b.bias);
            }
            // Re-writing the dequantised spec reproduces the file byte for byte.
            assert_eq!(back.to_bytes(format).unwrap(), buf.bytes());
        }
    }
}

#[test]
fn weights_are_borrowed_in_place() {
    let bytes = small(NeuronKind::Lif).to_bytes(WeightFormat::I16).unwrap();
    let buf = AlignedBuf::new(&bytes);
    let model = buf.model().unwrap();
    let range = buf.bytes().as_ptr_range();
    let snn_core::model::Weights::I16 { w, .. } = model.layers[0].weights else {
        panic!("expected i16")
    };
    assert!(range.contains(&(w.as_ptr() as *const u8)));
    assert_eq!(w.as_ptr() as usize % 16, 0, "blobs are 16-aligned");
}

#[test]
fn every_truncation_is_reported_as_truncated() {
    for format in [WeightFormat::F32, WeightFormat::I16, WeightFormat::I8] {
        let bytes = small(NeuronKind::Dn).to_bytes(format).unwrap();
        for n in 0..bytes.len() {
            match load(&bytes[..n]) {
                Err(ModelError::Truncated { needed, actual }) => assert!(actual == n && needed > n),
                other => panic!("{format:?} truncated to {n} of {}: {other:?}", bytes.len()),
            }
        }
    }
}

#[test]
fn preamble_errors_are_distinct() {
    let good = small(NeuronKind::Lif).to_bytes(WeightFormat::I16).unwrap();
    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(load(&b), Err(ModelError::BadMagic));
    let mut b = good.clone();
    b[4..6].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    assert_eq!(
        load(&b),
        Err(ModelError::UnsupportedVersion {
            found: FORMAT_VERSION + 1,
            supported: FORMAT_VERSION
        })
    );
    let mut b = good.clone();
    b[6] = 1;
    assert_eq!(load(&b), Err(ModelError::ReservedNonZero(1)));
    let mut b = good.clone();
    b.extend_from_slice(&[0; 16]);
    assert_eq!(load(&b), Err(ModelError::TrailingBytes(16)));
    let mut b = good.clone();
    let last = b.len() - 1;
    b[last] ^= 0x40;
    assert!(matches!(load(&b), Err(ModelError::ChecksumMismatch { .. })));
    // A header that postcard cannot decode: an enum tag far out of range.
    let mut b = good.clone();
    b[PREAMBLE_LEN] = 0xff;
    reseal(&mut b);
    assert_eq!(load(&b), Err(ModelError::HeaderDecode));
}

#[test]
fn misaligned_buffers_are_refused_not_read() {
    let bytes = small(NeuronKind::Lif).to_bytes(WeightFormat::I16).unwrap();
    let mut shifted = vec![0u8; bytes.len() + 1];
    shifted[1..].copy_from_slice(&bytes);
    let aligned = AlignedBuf::new(&shifted);
    assert_eq!(
        snn_core::Model::from_bytes(&aligned.bytes()[1..]).err(),
        Some(ModelError::Misaligned)
    );
}

#[test]
fn semantic_errors_are_distinct() {
    let mut spec = small(NeuronKind::Lif);
    spec.layers[1].weights[3] = f32::NAN;
    assert_eq!(
        spec.to_bytes(WeightFormat::F32),
        Err(ModelError::NonFinite("layer weights"))
    );
    let mut spec = small(NeuronKind::Lif);
    spec.enc_mu[0] = f32::INFINITY;
    assert_eq!(
        spec.to_bytes(WeightFormat::I16),
        Err(ModelError::NonFinite("encoder means"))
    );
    let mut spec = small(NeuronKind::Lif);
    spec.neuron.v_th = f32::NAN;
    assert_eq!(
        spec.to_bytes(WeightFormat::I16),
        Err(ModelError::NonFinite("v_th"))
    );
    let mut spec = small(NeuronKind::Lif);
    spec.neuron.v_decay = 1.5;
    assert_eq!(
        spec.to_bytes(WeightFormat::I16),
        Err(ModelError::ParamOutOfRange("v_decay"))
    );
    let mut spec = small(NeuronKind::Lif);
    spec.action_low[1] = 2.0;
    assert_eq!(
        spec.to_bytes(WeightFormat::I16),
        Err(ModelError::ParamOutOfRange("action bounds"))
    );
    let mut spec = small(NeuronKind::Lif);
    spec.layers[0].bias.pop();
    assert!(matches!(
        spec.to_bytes(WeightFormat::I16),
        Err(ModelError::InconsistentSizes(_))
    ));

    // A scale beyond MAX_SHIFT can only come from a foreign writer: patch the header's last shift.
    let spec = small(NeuronKind::Lif);
    let mut b = spec.to_bytes(WeightFormat::I16).unwrap();
    let model_shifts = AlignedBuf::new(&b).model().unwrap().header.shifts.clone();
    let header_len = u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize;
    let header = &b[PREAMBLE_LEN..PREAMBLE_LEN + header_len];
    // Shifts are encoded as a length byte followed by one byte each; find that run.
    let run: Vec<u8> = std::iter::once(model_shifts.len() as u8)
        .chain(model_shifts.iter().copied())
        .collect();
    let at = header
        .windows(run.len())
        .position(|w| w == run)
        .expect("shift run in header");
    b[PREAMBLE_LEN + at + 1] = 31;
    reseal(&mut b);
    assert_eq!(
        load(&b),
        Err(ModelError::ScaleOutOfRange {
            layer: 0,
            shift: 31
        })
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = load(&bytes);
    }

    #[test]
    fn valid_preamble_with_random_tail_never_panics(tail in proptest::collection::vec(any::<u8>(), 0..600), len in 0u32..700) {
        let mut b = b"SNNM".to_vec();
        b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        b.extend_from_slice(&[0, 0]);
        b.extend_from_slice(&len.to_le_bytes());
        b.extend_from_slice(&[0; 4]);
        b.extend_from_slice(&tail);
        reseal(&mut b);
        let _ = load(&b);
    }

    #[test]
    fn single_byte_corruption_is_always_rejected(pos in 0usize..10_000, flip in 1u8..=255) {
        let bytes = small(NeuronKind::Clif).to_bytes(WeightFormat::I8).unwrap();
        let mut b = bytes.clone();
        let pos = pos % b.len();
        b[pos] ^= flip;
        prop_assert!(load(&b).is_err());
    }
}
