//! Seeded fault injection on the sensor path and the link: noise, drops and corrupted bytes.

use crate::ConditionsError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// ChaCha stream of the fault draws ("HIL" in ASCII), apart from any other use of the seed.
pub const FAULT_STREAM: u64 = 0x0048_494C;

/// Which faults to inject, and how often.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Standard deviation of Gaussian sensor noise added before the ADC (observation units).
    pub noise: f64,
    /// Probability that a sensor frame is lost on the wire (no reply; the command is held).
    pub drop_rate: f64,
    /// Probability that one byte of a sensor frame is flipped on the wire (rejected by the CRC).
    pub corrupt_rate: f64,
}

impl FaultConfig {
    /// Checks that the rates are probabilities and the noise is a finite, non-negative sigma.
    pub fn validate(&self) -> Result<(), ConditionsError> {
        for (name, p) in [
            ("--drop-rate", self.drop_rate),
            ("--corrupt-rate", self.corrupt_rate),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(ConditionsError(format!("{name} {p} is not in [0, 1]")));
            }
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return Err(ConditionsError(format!(
                "--obs-noise {} must be finite and >= 0",
                self.noise
            )));
        }
        Ok(())
    }

    /// Whether no fault is injected.
    pub fn is_none(&self) -> bool {
        *self == FaultConfig::default()
    }
}

/// What happens to one sensor frame on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WireFate {
    /// Delivered intact.
    Delivered,
    /// Lost: the controller never sees it.
    Dropped,
    /// One byte XORed with `mask` (never producing a `0x00`, which would split the frame); the
    /// controller's CRC rejects it, so for the loop it is a period without a command.
    Corrupted {
        /// Draw that picks the byte: `draw % (frame length − 1)` (the delimiter excluded), so
        /// the draws do not depend on the frame's length and the trainer, which sends no frames,
        /// draws exactly what the HIL draws.
        draw: u32,
        /// Non-zero XOR mask.
        mask: u8,
    },
}

impl WireFate {
    /// Whether the controller gets the frame (and answers it with a command).
    pub fn delivered(self) -> bool {
        self == WireFate::Delivered
    }
}

/// The fault generator of one episode.
///
/// Seeded with the episode's env seed on a separate ChaCha stream, so an episode's faults do not
/// depend on how many episodes ran before it, nor on the env's own reset noise.
pub struct Faults {
    config: FaultConfig,
    rng: ChaCha8Rng,
    noise: Option<Normal<f64>>,
}

impl Faults {
    /// Faults for the episode with env seed `seed`.
    pub fn new(config: FaultConfig, seed: u64) -> Result<Self, ConditionsError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(FAULT_STREAM);
        let noise = if config.noise > 0.0 {
            Some(
                Normal::new(0.0, config.noise)
                    .map_err(|e| ConditionsError(format!("--obs-noise: {e}")))?,
            )
        } else {
            None
        };
        Ok(Faults { config, rng, noise })
    }

    /// The generator's position, to continue an episode exactly after a checkpoint.
    pub fn position(&self) -> u128 {
        self.rng.get_word_pos()
    }

    /// Moves the generator to `position` (from [`Faults::position`] of the same seed).
    pub fn set_position(&mut self, position: u128) {
        self.rng.set_word_pos(position);
    }

    /// A draw in `0..n` from the fault stream (per-episode randomised conditions).
    pub fn draw_range(&mut self, n: u32) -> u32 {
        self.rng.random_range(0..n.max(1))
    }

    /// Adds sensor noise to `obs` in place (nothing is drawn without noise).
    pub fn perturb(&mut self, obs: &mut [f64]) {
        if let Some(n) = &self.noise {
            for x in obs {
                *x += n.sample(&mut self.rng);
            }
        }
    }

    /// Decides the fate of this period's sensor frame.
    pub fn fate(&mut self) -> WireFate {
        if self.config.drop_rate > 0.0 && self.rng.random_bool(self.config.drop_rate) {
            return WireFate::Dropped;
        }
        if self.config.corrupt_rate > 0.0 && self.rng.random_bool(self.config.corrupt_rate) {
            let draw = self.rng.random::<u32>();
            let bit = self.rng.random_range(0..8u8);
            return WireFate::Corrupted {
                draw,
                mask: 1 << bit,
            };
        }
        WireFate::Delivered
    }
}

/// Applies a corruption to `frame` (delimiter included); a flip that would create a `0x00`
/// flips the next bit instead, so the damaged frame stays one frame (a split would make two
/// replies and desynchronise).
pub fn corrupt(frame: &mut [u8], draw: u32, mask: u8) {
    let body = frame.len().saturating_sub(1);
    if body == 0 {
        return;
    }
    let index = draw as usize % body;
    if let Some(b) = frame.get_mut(index) {
        let m = if *b ^ mask == 0 {
            mask.rotate_left(1)
        } else {
            mask
        };
        *b ^= m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_faults_and_rates_are_checked() {
        let cfg = FaultConfig {
            noise: 0.1,
            drop_rate: 0.3,
            corrupt_rate: 0.3,
        };
        let draw = |seed| {
            let mut f = Faults::new(cfg, seed).unwrap();
            (0..50).map(|_| f.fate()).collect::<Vec<_>>()
        };
        assert_eq!(draw(3), draw(3));
        assert_ne!(draw(3), draw(4));
        let bad = FaultConfig {
            drop_rate: 1.5,
            ..cfg
        };
        assert!(Faults::new(bad, 0).is_err());
    }

    #[test]
    fn corruption_never_makes_a_delimiter() {
        let mut frame = [0x01u8, 0x80, 0x05, 0x00];
        corrupt(&mut frame, 0, 0x01);
        assert_eq!(frame[0], 0x03);
        corrupt(&mut frame, 1, 0x80);
        assert_eq!(frame[1], 0x80 ^ 0x01);
        // Draws wrap over the body; the delimiter is never touched.
        corrupt(&mut frame, 5, 0x04);
        assert_eq!(frame[2], 0x05 ^ 0x04);
        assert_eq!(frame[3], 0x00);
        corrupt(&mut [0u8], 7, 0x01);
    }
}
