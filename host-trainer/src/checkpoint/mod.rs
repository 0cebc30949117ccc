//! Checkpoints: everything a run needs to continue exactly, in one self-checking file.
//!
//! Layout: magic `SNNCKPT1`, a u64 length and a JSON header ([`Meta`]), the f32 arrays the
//! header lists (raw little-endian, in order), and a CRC-32 of all preceding bytes. Files are
//! written through a temporary file and a rename, so a crash never leaves a partial checkpoint.
//! Reading never panics: every size in the header is checked against the file before use.
//!
//! [`state`] turns a learner and its loop state into a checkpoint and back.

pub mod state;

use crate::config::TrainConfig;
use crate::logs::{EvalRow, IntervalSums, MetricRow};
use crate::run_dir::write_atomic;
use serde::{Deserialize, Serialize};
use std::path::Path;

const MAGIC: &[u8; 8] = b"SNNCKPT1";

/// Why a checkpoint could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("cannot access checkpoint {path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not a checkpoint of this format.
    #[error("{0} is not a checkpoint (bad magic)")]
    BadMagic(String),
    /// Shorter than its header says.
    #[error("checkpoint {0} is truncated")]
    Truncated(String),
    /// The CRC does not match: the file is corrupt.
    #[error("checkpoint {0} is corrupt (checksum mismatch)")]
    Corrupt(String),
    /// The JSON header does not parse.
    #[error("checkpoint {path} has an unreadable header: {source}")]
    Header {
        /// File path.
        path: String,
        /// The parse error.
        source: serde_json::Error,
    },
    /// The content does not fit the networks it is restored into.
    #[error("checkpoint does not match the run: {0}")]
    Mismatch(String),
}

/// The state of a ChaCha8 generator, exactly restorable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RngState {
    /// Seed.
    pub seed: [u8; 32],
    /// Stream.
    pub stream: u64,
    /// Position in the stream, in 32-bit words (u128 as a string, JSON has no u128).
    pub word_pos: String,
}

/// Everything but the large arrays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// The run's configuration.
    pub config: TrainConfig,
    /// Env steps taken.
    pub t: u64,
    /// Training iterations taken.
    pub total_it: u64,
    /// The trainer's generator.
    pub rng: RngState,
    /// Partial sums of the current logging interval (checkpoints before the names hold them as
    /// an array of six, which still reads).
    pub interval: IntervalSums,
    /// Evaluations so far.
    pub evals: Vec<EvalRow>,
    /// Metric rows so far.
    pub metrics: Vec<MetricRow>,
    /// Replay: capacity, length, next write position.
    pub replay: [usize; 3],
    /// The episode in progress, for a checkpoint taken mid-episode (absent in older files).
    #[serde(default)]
    pub episode: Option<mujoco_tasks::EpisodeState>,
    /// The loop's side of that episode (absent in older files and for ideal-loop runs that
    /// predate it: then the env's observation is the input).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loop_episode: Option<crate::control_loop::LoopEpisode>,
    /// The seed of the episode in progress (env reset and loop faults).
    #[serde(default)]
    pub episode_seed: u64,
    /// Evaluations in the ideal loop, for runs trained under other conditions.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub nominal_evals: Vec<EvalRow>,
    /// Optimiser steps by name.
    pub adam: Vec<(String, u64)>,
    /// Names and lengths of the arrays that follow the header.
    pub arrays: Vec<(String, usize)>,
}

/// A checkpoint in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// Header.
    pub meta: Meta,
    /// Arrays in header order.
    pub data: Vec<Vec<f32>>,
}

impl Checkpoint {
    /// The array called `name`, if present.
    pub fn array(&self, name: &str) -> Result<&[f32], CheckpointError> {
        self.meta
            .arrays
            .iter()
            .position(|(n, _)| n == name)
            .and_then(|i| self.data.get(i))
            .map(Vec::as_slice)
            .ok_or_else(|| CheckpointError::Mismatch(format!("array {name} missing")))
    }

    /// Encodes the checkpoint.
    pub fn to_bytes(&self) -> Vec<u8> {
        let header = serde_json::to_vec(&self.meta).expect("checkpoint metadata serialises");
        let total: usize = self.data.iter().map(|a| a.len() * 4).sum();
        let mut out = Vec::with_capacity(8 + 8 + header.len() + total + 4);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        out.extend_from_slice(&header);
        for a in &self.data {
            a.iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
        }
        let crc = snn_core::crc32(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Decodes and checks a checkpoint; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &str) -> Result<Self, CheckpointError> {
        if bytes.len() < 8 || &bytes[..8] != MAGIC {
            return Err(if bytes.len() < 8 && MAGIC.starts_with(bytes) {
                CheckpointError::Truncated(path.into())
            } else {
                CheckpointError::BadMagic(path.into())
            });
        }
        let truncated = || CheckpointError::Truncated(path.into());
        let len_bytes: [u8; 8] = bytes
            .get(8..16)
            .ok_or_else(truncated)?
            .try_into()
            .expect("8 bytes");
        let header_len = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|_| truncated())?;
        let header_end = 16usize.checked_add(header_len).ok_or_else(truncated)?;
        if bytes.len() < header_end.saturating_add(4) {
            return Err(truncated());
        }
        let body = &bytes[..bytes.len() - 4];
        let stored = u32::from_le_bytes(bytes[bytes.len() - 4..].try_into().expect("4 bytes"));
        let meta: Meta = match serde_json::from_slice(&bytes[16..header_end]) {
            Ok(m) => m,
            // A cut inside the arrays leaves the header intact; a cut inside the header does not.
            Err(_) if snn_core::crc32(body) != stored => {
                return Err(CheckpointError::Corrupt(path.into()));
            }
            Err(source) => {
                return Err(CheckpointError::Header {
                    path: path.into(),
                    source,
                });
            }
        };
        // Sizes come from the file: a crafted header must not overflow them.
        let need = meta.arrays.iter().try_fold(header_end + 4, |acc, (_, n)| {
            n.checked_mul(4)?.checked_add(acc)
        });
        let need = match need {
            Some(n) => n,
            None => return Err(CheckpointError::Corrupt(path.into())),
        };
        if bytes.len() < need {
            return Err(truncated());
        }
        if bytes.len() > need || snn_core::crc32(body) != stored {
            return Err(CheckpointError::Corrupt(path.into()));
        }
        let mut at = header_end;
        let data = meta
            .arrays
            .iter()
            .map(|(_, n)| {
                let a = bytes[at..at + n * 4]
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().expect("4")))
                    .collect();
                at += n * 4;
                a
            })
            .collect();
        Ok(Checkpoint { meta, data })
    }

    /// Writes the checkpoint atomically to `path`.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        write_atomic(path, &self.to_bytes()).map_err(|source| CheckpointError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads and checks the checkpoint at `path`.
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: name.clone(),
            source,
        })?;
        Self::from_bytes(&bytes, &name)
    }
}
