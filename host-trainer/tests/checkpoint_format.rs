//! Checkpoint files from outside: any truncation, random bytes or a crafted header is refused
//! with an error and never panics; the interval sums of older checkpoints still read.

use host_trainer::checkpoint::{Checkpoint, CheckpointError, Meta, RngState};
use host_trainer::config::{ActorKind, TargetKind, TrainConfig};
use host_trainer::logs::IntervalSums;
use proptest::prelude::*;

fn sample() -> Checkpoint {
    let arrays = vec![("actor".to_string(), 5), ("critic".to_string(), 3)];
    Checkpoint {
        meta: Meta {
            config: TrainConfig::paper("Hopper-v4", ActorKind::Lif, TargetKind::Proxy),
            t: 1234,
            total_it: 200,
            rng: RngState {
                seed: [7; 32],
                stream: 0,
                word_pos: "99".into(),
            },
            interval: IntervalSums {
                critic_loss: 1.5,
                critic_updates: 3.0,
                ..Default::default()
            },
            evals: Vec::new(),
            metrics: Vec::new(),
            replay: [10, 5, 5],
            episode: Some(mujoco_tasks::EpisodeState {
                env: "Hopper-v4".into(),
                physics: vec![0.5, -1.25, 3.0],
                elapsed_steps: 17,
                obs: vec![0.1; 11],
                step_start: 0.25,
            }),
            loop_episode: Some(host_trainer::control_loop::LoopEpisode {
                plant: None,
                history: vec![0.25],
                last: vec![0.25],
                input: vec![0.1; 12],
                delivered: false,
            }),
            episode_seed: 42,
            nominal_evals: Vec::new(),
            adam: vec![("actor".into(), 3)],
            arrays,
        },
        data: vec![vec![1.0, 2.0, 3.0, 4.0, 5.0], vec![-1.0, 0.5, 0.25]],
    }
}

/// The header's JSON with `edit` applied, re-framed with a valid length and CRC: only the checks
/// on the content can refuse it.
fn with_header(edit: impl FnOnce(&mut serde_json::Value), data_bytes: &[u8]) -> Vec<u8> {
    let bytes = sample().to_bytes();
    let len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&bytes[16..16 + len]).unwrap();
    edit(&mut json);
    let header = serde_json::to_vec(&json).unwrap();
    let mut out = b"SNNCKPT1".to_vec();
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(data_bytes);
    let crc = snn_core::crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

#[test]
fn round_trip() {
    let ck = sample();
    assert_eq!(Checkpoint::from_bytes(&ck.to_bytes(), "x").unwrap(), ck);
}

#[test]
fn crafted_array_sizes_are_refused_without_panicking() {
    let data: Vec<u8> = sample()
        .data
        .iter()
        .flatten()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    for n in [u64::MAX, u64::MAX / 4 + 1, 1 << 40, 6] {
        let bytes = with_header(|j| j["arrays"][0][1] = serde_json::json!(n), &data);
        let err = Checkpoint::from_bytes(&bytes, "crafted").unwrap_err();
        assert!(
            matches!(
                err,
                CheckpointError::Truncated(_) | CheckpointError::Corrupt(_)
            ),
            "array of {n} values: {err}"
        );
    }
    // A header length beyond the file.
    let mut bytes = sample().to_bytes();
    bytes[8..16].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(Checkpoint::from_bytes(&bytes, "crafted").is_err());
}

#[test]
fn interval_sums_of_older_checkpoints_still_read() {
    let named: IntervalSums = serde_json::from_str(
        r#"{"critic_loss":1,"critic_updates":2,"actor_loss":3,"actor_updates":4,"proxy_loss":5,"proxy_updates":6}"#,
    )
    .unwrap();
    let indexed: IntervalSums = serde_json::from_str("[1, 2, 3, 4, 5, 6]").unwrap();
    assert_eq!(named, indexed);
    assert_eq!(indexed.actor_updates, 4.0);
    assert_eq!(indexed.proxy_loss, 5.0);
    // Written by name from now on.
    let text = serde_json::to_string(&indexed).unwrap();
    assert!(text.contains("\"critic_updates\":2.0"), "{text}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn truncations_are_refused(cut in 0usize..10_000) {
        let bytes = sample().to_bytes();
        let cut = cut % bytes.len();
        prop_assert!(Checkpoint::from_bytes(&bytes[..cut], "cut").is_err());
    }

    #[test]
    fn flipped_bytes_are_refused(at in 0usize..10_000, bit in 0u8..8) {
        let mut bytes = sample().to_bytes();
        let at = at % bytes.len();
        bytes[at] ^= 1 << bit;
        prop_assert!(Checkpoint::from_bytes(&bytes, "flipped").is_err());
    }

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512), magic in any::<bool>()) {
        let mut bytes = bytes;
        if magic && bytes.len() >= 8 {
            bytes[..8].copy_from_slice(b"SNNCKPT1");
        }
        prop_assert!(Checkpoint::from_bytes(&bytes, "random").is_err());
    }
}
