//! Model file: write/read round trip, every rejection, and robustness against arbitrary bytes.

mod common;

use common::random_spec;
use proptest::prelude::*;
use snn_core::model::{
    ARCH_FORMAT_VERSION, FORMAT_VERSION, MAX_PROVENANCE_STR, MAX_SHIFT, OLDEST_FORMAT_VERSION,
    POPSAN_FORMAT_VERSION, PREAMBLE_LEN,
};
use snn_core::{
    ActionHistory, AlignedBuf, Architecture, Decoder, Encoder, LoopRecord, MAX_HISTORY, ModelError,
    ModelSpec, NeuronKind, Provenance, WeightFormat, crc32, with_architecture,
};
use std::path::PathBuf;

fn small(kind: NeuronKind) -> ModelSpec {
    random_spec(7, kind, 3, 2, &[12, 8], 1.5)
}

const PROVENANCE: Provenance<'static> = Provenance {
    env: "InvertedDoublePendulum-v4",
    method: "pt-lif",
    run: "idp-pt-lif-s0",
    trainer_version: "host-trainer 0.1.0 (git abc1234)",
    steps: 61_000,
    seed: 0,
    eval_return: 9349.4,
};

/// A version-1 file from the golden fixtures (the writer only writes version 2).
fn v1_fixture(name: &str) -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("tests/golden/{name}.snn"));
    std::fs::read(path).unwrap()
}

fn header_len(b: &[u8]) -> usize {
    u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize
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

fn assert_every_truncation_is_truncated(bytes: &[u8], what: &str) {
    for n in 0..bytes.len() {
        match load(&bytes[..n]) {
            Err(ModelError::Truncated { needed, actual }) => assert!(actual == n && needed > n),
            other => panic!("{what} truncated to {n} of {}: {other:?}", bytes.len()),
        }
    }
}

#[test]
fn every_truncation_is_reported_as_truncated() {
    for format in [WeightFormat::F32, WeightFormat::I16, WeightFormat::I8] {
        let spec = small(NeuronKind::Dn);
        let bytes = spec.to_bytes(format).unwrap();
        assert_every_truncation_is_truncated(&bytes, &format!("{format:?}"));
        let bytes = spec.to_bytes_with_provenance(format, &PROVENANCE).unwrap();
        assert_every_truncation_is_truncated(&bytes, &format!("{format:?} with provenance"));
    }
    assert_every_truncation_is_truncated(&v1_fixture("dn_i16"), "version-1 dn_i16");
}

#[test]
fn provenance_round_trips_and_is_optional() {
    let spec = small(NeuronKind::Clif);
    for format in [WeightFormat::F32, WeightFormat::I16, WeightFormat::I8] {
        let plain = spec.to_bytes(format).unwrap();
        let with = spec.to_bytes_with_provenance(format, &PROVENANCE).unwrap();
        for b in [&plain, &with] {
            assert_eq!(u16::from_le_bytes([b[4], b[5]]), POPSAN_FORMAT_VERSION);
        }
        let (plain, with) = (AlignedBuf::new(&plain), AlignedBuf::new(&with));
        let (plain, with) = (plain.model().unwrap(), with.model().unwrap());
        assert_eq!(plain.provenance(), None);
        assert_eq!(with.provenance(), Some(PROVENANCE));
        // The record changes nothing else.
        assert_eq!(plain.header, with.header);
        assert_eq!(ModelSpec::from_model(&plain), ModelSpec::from_model(&with));
    }
}

#[test]
fn version_1_files_read_as_before() {
    // lif_i16.snn is random_spec(100, Lif, 4, 2, [32, 24], 2.0) written as version 1.
    let spec = random_spec(100, NeuronKind::Lif, 4, 2, &[32, 24], 2.0);
    let v1 = AlignedBuf::new(&v1_fixture("lif_i16"));
    let v2 = AlignedBuf::new(&spec.to_bytes(WeightFormat::I16).unwrap());
    let (m1, m2) = (v1.model().unwrap(), v2.model().unwrap());
    assert_eq!(m1.provenance(), None);
    assert_eq!(m1.header, m2.header);
    assert_eq!(ModelSpec::from_model(&m1), ModelSpec::from_model(&m2));
}

#[test]
fn versions_are_read_by_their_own_layout() {
    // A version-1 file relabelled 2 lacks the provenance option: the header ends too early.
    let mut b = v1_fixture("lif_i16");
    b[4..6].copy_from_slice(&2u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(load(&b), Err(ModelError::HeaderDecode));
    // A version-2 file relabelled 1 has bytes after the version-1 header.
    for bytes in [
        small(NeuronKind::Lif).to_bytes(WeightFormat::I16).unwrap(),
        small(NeuronKind::Lif)
            .to_bytes_with_provenance(WeightFormat::I16, &PROVENANCE)
            .unwrap(),
    ] {
        let mut b = bytes;
        b[4..6].copy_from_slice(&1u16.to_le_bytes());
        reseal(&mut b);
        assert_eq!(load(&b), Err(ModelError::HeaderDecode));
    }
    for version in [0, OLDEST_FORMAT_VERSION - 1, FORMAT_VERSION + 1, u16::MAX] {
        let mut b = v1_fixture("lif_i8");
        b[4..6].copy_from_slice(&version.to_le_bytes());
        assert_eq!(
            load(&b),
            Err(ModelError::UnsupportedVersion {
                found: version,
                supported: FORMAT_VERSION
            })
        );
    }
}

#[test]
fn invalid_provenance_records_are_refused() {
    let spec = small(NeuronKind::Lif);
    let write = |p: &Provenance<'_>| spec.to_bytes_with_provenance(WeightFormat::I8, p);
    let long = "x".repeat(MAX_PROVENANCE_STR + 1);
    let longest = "é".repeat(MAX_PROVENANCE_STR / 2);
    assert!(
        write(&Provenance {
            run: &longest,
            ..PROVENANCE
        })
        .is_ok()
    );
    for p in [
        Provenance {
            env: &long,
            ..PROVENANCE
        },
        Provenance {
            method: &long,
            ..PROVENANCE
        },
        Provenance {
            run: &long,
            ..PROVENANCE
        },
        Provenance {
            trainer_version: &long,
            ..PROVENANCE
        },
    ] {
        assert_eq!(
            write(&p),
            Err(ModelError::InconsistentSizes(
                "provenance string longer than MAX_PROVENANCE_STR bytes"
            ))
        );
    }
    assert_eq!(
        write(&Provenance {
            run: "a\x1b[2Jb",
            ..PROVENANCE
        }),
        Err(ModelError::ParamOutOfRange("provenance strings"))
    );
    for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert_eq!(
            write(&Provenance {
                eval_return: x,
                ..PROVENANCE
            }),
            Err(ModelError::NonFinite("eval_return"))
        );
    }

    // Damage a written record where the writer cannot: invalid UTF-8 and a bad option tag.
    let good = write(&PROVENANCE).unwrap();
    let end = PREAMBLE_LEN + header_len(&good);
    let env_at = good[..end]
        .windows(PROVENANCE.env.len())
        .position(|w| w == PROVENANCE.env.as_bytes())
        .unwrap();
    let mut b = good.clone();
    b[env_at] = 0xff;
    reseal(&mut b);
    assert_eq!(load(&b), Err(ModelError::HeaderDecode), "invalid UTF-8");
    // The option tag is the byte before the env string's length.
    let mut b = good.clone();
    b[env_at - 2] = 2;
    reseal(&mut b);
    assert_eq!(load(&b), Err(ModelError::HeaderDecode), "option tag 2");
    assert!(load(&good).is_ok());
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

/// The baselines' architectures: MDC-SAN's current encoder, ILC-SAN's intra-layer connections
/// with the last-membrane decoder, and the other membrane readouts.
fn architectures() -> [Architecture; 4] {
    let a = Architecture::POPSAN;
    [
        Architecture {
            encoder: Encoder::Current,
            ..a
        },
        Architecture {
            decoder: Decoder::LastMem,
            intra: true,
            ..a
        },
        Architecture {
            decoder: Decoder::MeanMem,
            mem_decay: 0.5,
            ..a
        },
        Architecture {
            encoder: Encoder::Current,
            decoder: Decoder::MaxMem,
            intra: true,
            ..a
        },
    ]
}

fn small_with(arch: Architecture) -> ModelSpec {
    with_architecture(small(NeuronKind::Clif), arch, 3)
}

#[test]
fn version_3_records_the_architecture_and_round_trips() {
    for arch in architectures() {
        let spec = small_with(arch);
        for format in [WeightFormat::F32, WeightFormat::I16, WeightFormat::I8] {
            for bytes in [
                spec.to_bytes(format).unwrap(),
                spec.to_bytes_with_provenance(format, &PROVENANCE).unwrap(),
            ] {
                assert_eq!(
                    u16::from_le_bytes([bytes[4], bytes[5]]),
                    ARCH_FORMAT_VERSION
                );
                assert_every_truncation_is_truncated(&bytes, &format!("{arch:?} {format:?}"));
                let buf = AlignedBuf::new(&bytes);
                let m = buf.model().unwrap();
                assert_eq!(
                    Architecture {
                        intra_shift: 0,
                        ..m.arch
                    },
                    arch
                );
                assert_eq!(m.intra.is_some(), arch.intra);
                assert_eq!(
                    m.intra.is_some_and(|i| !i.bias_q.is_empty()),
                    arch.intra && format != WeightFormat::F32
                );
                let back = ModelSpec::from_model(&m);
                if format == WeightFormat::F32 {
                    assert_eq!(back, spec);
                } else if let (Some(a), Some(b)) = (&back.intra, &spec.intra) {
                    // Dequantised weights lie within half a quantisation step of the originals.
                    let step = libm::exp2f(-(m.arch.intra_shift as f32));
                    for (x, y) in a.weights.iter().zip(&b.weights) {
                        assert!((x - y).abs() <= 0.5 * step + 1e-9, "{x} vs {y}");
                    }
                }
            }
        }
    }
}

#[test]
fn architecture_errors_are_distinct() {
    let spec = small_with(architectures()[1]);
    let mut bad = spec.clone();
    bad.intra = None;
    assert!(matches!(
        bad.to_bytes(WeightFormat::I16),
        Err(ModelError::InconsistentSizes(_))
    ));
    let mut bad = spec.clone();
    bad.intra.as_mut().unwrap().weights.pop();
    assert!(matches!(
        bad.to_bytes(WeightFormat::I16),
        Err(ModelError::InconsistentSizes(_))
    ));
    let mut bad = spec.clone();
    bad.intra.as_mut().unwrap().weights[4] = f32::NAN;
    assert_eq!(
        bad.to_bytes(WeightFormat::I16),
        Err(ModelError::NonFinite("intra-layer weights"))
    );
    let mut bad = spec.clone();
    bad.intra.as_mut().unwrap().bias[0] = f32::INFINITY;
    assert_eq!(
        bad.to_bytes(WeightFormat::F32),
        Err(ModelError::NonFinite("intra-layer biases"))
    );
    for (decay, err) in [
        (f32::NAN, ModelError::NonFinite("mem_decay")),
        (1.5, ModelError::ParamOutOfRange("mem_decay")),
        (-0.1, ModelError::ParamOutOfRange("mem_decay")),
    ] {
        let mut bad = spec.clone();
        bad.arch.mem_decay = decay;
        assert_eq!(bad.to_bytes(WeightFormat::I16), Err(err));
    }
    let mut bad = small_with(architectures()[0]);
    bad.arch.mem_decay = 0.5;
    assert!(matches!(
        bad.to_bytes(WeightFormat::I16),
        Err(ModelError::InconsistentSizes(_))
    ));

    // A foreign writer's intra-layer scale: the architecture record is the header's last bytes
    // before the provenance option (encoder, decoder, mem_decay, intra, intra_shift, then 0).
    let mut b = spec.to_bytes(WeightFormat::I16).unwrap();
    let end = PREAMBLE_LEN + header_len(&b);
    assert_eq!(b[end - 1], 0, "no provenance record");
    b[end - 2] = MAX_SHIFT + 1;
    reseal(&mut b);
    assert_eq!(
        load(&b),
        Err(ModelError::ScaleOutOfRange {
            layer: 3,
            shift: MAX_SHIFT + 1
        })
    );
    // A version-3 file relabelled 2 reads the architecture record as the provenance option.
    let mut b = spec.to_bytes(WeightFormat::I16).unwrap();
    b[4..6].copy_from_slice(&2u16.to_le_bytes());
    reseal(&mut b);
    assert!(load(&b).is_err());
    // A version-2 file relabelled 3 lacks the architecture record.
    let mut b = small(NeuronKind::Lif).to_bytes(WeightFormat::I16).unwrap();
    b[4..6].copy_from_slice(&3u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(load(&b), Err(ModelError::HeaderDecode));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Any damage to a version-3 file with intra-layer weights is caught by the CRC, and with the
    /// CRC fixed, damage to its header (the architecture record included) never panics.
    #[test]
    fn damaged_version_3_files_are_rejected_or_read_safely(
        pos in 0usize..10_000,
        flip in 1u8..=255,
        which in 0usize..4,
        damage in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..4),
    ) {
        let bytes = small_with(architectures()[which]).to_bytes(WeightFormat::I8).unwrap();
        let mut b = bytes.clone();
        let at = pos % b.len();
        b[at] ^= flip;
        prop_assert!(load(&b).is_err());
        let mut b = bytes;
        let header = PREAMBLE_LEN..PREAMBLE_LEN + header_len(&b);
        for (at, byte) in damage {
            b[header.start + at % header.len()] = byte;
        }
        reseal(&mut b);
        let _ = load(&b);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = load(&bytes);
    }

    #[test]
    fn valid_preamble_with_random_tail_never_panics(
        tail in proptest::collection::vec(any::<u8>(), 0..600),
        len in 0u32..700,
        version in OLDEST_FORMAT_VERSION..=FORMAT_VERSION,
    ) {
        let mut b = b"SNNM".to_vec();
        b.extend_from_slice(&version.to_le_bytes());
        b.extend_from_slice(&[0, 0]);
        b.extend_from_slice(&len.to_le_bytes());
        b.extend_from_slice(&[0; 4]);
        b.extend_from_slice(&tail);
        reseal(&mut b);
        let _ = load(&b);
    }

    #[test]
    fn single_byte_corruption_is_always_rejected(pos in 0usize..10_000, flip in 1u8..=255) {
        let spec = small(NeuronKind::Clif);
        for bytes in [
            spec.to_bytes(WeightFormat::I8).unwrap(),
            spec.to_bytes_with_provenance(WeightFormat::I8, &PROVENANCE).unwrap(),
            v1_fixture("clif_i16"),
        ] {
            let mut b = bytes.clone();
            let pos = pos % b.len();
            b[pos] ^= flip;
            prop_assert!(load(&b).is_err());
        }
    }

    /// Random strings and numbers: written iff the loader's rules allow them, then read back
    /// exactly; the header region of the result, with its CRC fixed, survives any byte values.
    #[test]
    fn random_provenance_is_written_iff_valid_and_read_back(
        env in "\\PC{0,40}|.{0,300}",
        method in ".{0,20}",
        run in "[a-z0-9-]{0,300}",
        trainer_version in "[ -~]{0,60}|\\PC{0,300}",
        steps in any::<u64>(),
        seed in any::<u64>(),
        eval_return in any::<f32>(),
        damage in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..4),
    ) {
        let p = Provenance { env: &env, method: &method, run: &run, trainer_version: &trainer_version, steps, seed, eval_return };
        let strings = [p.env, p.method, p.run, p.trainer_version];
        let valid = strings.iter().all(|s| s.len() <= MAX_PROVENANCE_STR && !s.chars().any(char::is_control))
            && eval_return.is_finite();
        let written = small(NeuronKind::Lif).to_bytes_with_provenance(WeightFormat::I16, &p);
        prop_assert_eq!(written.is_ok(), valid, "{:?}", written);
        if let Ok(bytes) = written {
            let buf = AlignedBuf::new(&bytes);
            prop_assert_eq!(buf.model().unwrap().provenance(), Some(p));
            let mut b = bytes.clone();
            let header = PREAMBLE_LEN..PREAMBLE_LEN + header_len(&b);
            for (at, byte) in damage {
                b[header.start + at % header.len()] = byte;
            }
            reseal(&mut b);
            let _ = load(&b);
        }
    }
}

/// A model keeping `history` commands: 3 sensor values plus 2 actions per command.
fn with_history(history: u8) -> ModelSpec {
    let mut spec = random_spec(
        7,
        NeuronKind::Lif,
        3 + 2 * history as usize,
        2,
        &[12, 8],
        1.5,
    );
    spec.control = LoopRecord {
        history,
        latency: history,
        latency_min: 0,
        obs_bits: 12,
        act_bits: 10,
        noise: 0.01,
        drop_rate: 0.05,
        corrupt_rate: 0.05,
    };
    spec
}

#[test]
fn version_4_records_the_loop_and_round_trips() {
    for arch in [Architecture::POPSAN, architectures()[2]] {
        let spec = with_architecture(with_history(2), arch, 3);
        for format in [WeightFormat::F32, WeightFormat::I16, WeightFormat::I8] {
            let bytes = spec.to_bytes_with_provenance(format, &PROVENANCE).unwrap();
            assert_eq!(u16::from_le_bytes([bytes[4], bytes[5]]), FORMAT_VERSION);
            assert_every_truncation_is_truncated(&bytes, &format!("{arch:?} {format:?}"));
            let buf = AlignedBuf::new(&bytes);
            let m = buf.model().unwrap();
            assert_eq!(m.control, spec.control);
            assert_eq!(m.sensor_dim(), 3);
            assert_eq!(m.provenance(), Some(PROVENANCE));
            assert_eq!(ActionHistory::<f32>::for_model(&m).width(), 4);
            if format == WeightFormat::F32 {
                assert_eq!(ModelSpec::from_model(&m), spec);
            }
        }
    }
    // Without a loop record nothing changes: the older versions are written as before.
    let mut nominal = with_history(0);
    nominal.control = LoopRecord::NOMINAL;
    let b = nominal.to_bytes(WeightFormat::I16).unwrap();
    assert_eq!(u16::from_le_bytes([b[4], b[5]]), POPSAN_FORMAT_VERSION);
    assert_eq!(
        AlignedBuf::new(&b).model().unwrap().control,
        LoopRecord::NOMINAL
    );
}

#[test]
fn loop_records_a_controller_cannot_honour_are_refused() {
    let base = with_history(1);
    let refused = |f: &dyn Fn(&mut LoopRecord)| {
        let mut s = base.clone();
        f(&mut s.control);
        s.to_bytes(WeightFormat::I16).unwrap_err()
    };
    assert!(matches!(
        refused(&|c| c.history = MAX_HISTORY as u8 + 1),
        ModelError::ParamOutOfRange(_)
    ));
    // History 3 of 2 actions is all 5 inputs: no sensor value would remain.
    assert!(matches!(
        refused(&|c| c.history = 3),
        ModelError::InconsistentSizes(_)
    ));
    assert_eq!(
        refused(&|c| c.drop_rate = f32::NAN),
        ModelError::NonFinite("drop_rate")
    );
    assert_eq!(
        refused(&|c| c.corrupt_rate = 1.5),
        ModelError::ParamOutOfRange("corrupt_rate")
    );
    assert_eq!(
        refused(&|c| c.noise = -0.1),
        ModelError::ParamOutOfRange("noise")
    );
    assert_eq!(
        refused(&|c| c.act_bits = 1),
        ModelError::ParamOutOfRange("converter bits")
    );
    assert_eq!(
        refused(&|c| c.latency_min = 3),
        ModelError::ParamOutOfRange("latency_min above latency")
    );
}
