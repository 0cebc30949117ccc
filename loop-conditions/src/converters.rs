//! The plant's converters: the ADC that digitises observations and the PWM stage that turns
//! the controller's Q15.16 action into an applied command.
//!
//! Both are integer mappings shared with the wire protocol ([`hil_link::adc`]), so the two
//! controller backends see exactly the same inputs and their commands map to the same outputs,
//! and the trainer sees the same values as the controller.

use crate::ConditionsError;
use hil_link::{MAX_OBS, Observation};
use snn_core::Q16;

/// Default observation full scales (± per dimension) for a task.
///
/// InvertedDoublePendulum-v4: the cart slider is limited to ±1 m and sin/cos lie in ±1, so
/// the first five channels span ±1; the three velocities and three constraint forces are
/// clipped to ±10 by the environment, so those channels span ±10. Other tasks clip their
/// velocities to ±10 too, so ±10 on every channel is the safe default there.
pub fn default_obs_range(env: &str, obs_dim: usize) -> Vec<f64> {
    match env {
        "InvertedDoublePendulum-v4" if obs_dim == 11 => {
            let mut r = vec![1.0; 5];
            r.extend([10.0; 6]);
            r
        }
        _ => vec![10.0; obs_dim],
    }
}

/// `x` as Q15.16 bits, saturating, as the in-process fixed-point evaluation converts (NaN → 0,
/// which `saturating_from_num` would panic on).
pub fn q16_bits(x: f32) -> i32 {
    if x.is_nan() {
        0
    } else {
        Q16::saturating_from_num(x).to_bits()
    }
}

/// A per-channel ADC: `bits` of resolution over ±`full_scale[i]`, or none (Q15.16 as is).
#[derive(Clone, Debug, PartialEq)]
pub struct Adc {
    bits: Option<u8>,
    /// Full scales as Q15.16 bits, one per channel.
    full_scale: Vec<i32>,
}

impl Adc {
    /// An ADC with `bits` (1..=16, `None` = unquantised) and per-channel ranges `full_scale`.
    pub fn new(bits: Option<u8>, full_scale: &[f64]) -> Result<Self, ConditionsError> {
        if let Some(b) = bits
            && !(1..=16).contains(&b)
        {
            return Err(ConditionsError(format!(
                "--obs-bits {b}: ADC resolution must be 1..=16 (0 = unquantised)"
            )));
        }
        if full_scale.len() > MAX_OBS {
            return Err(ConditionsError(format!(
                "{} observation channels exceed the protocol's {MAX_OBS}",
                full_scale.len()
            )));
        }
        let full_scale = full_scale
            .iter()
            .map(|&r| {
                let bits = q16_bits(r as f32);
                if r.is_finite() && bits > 0 {
                    Ok(bits)
                } else {
                    Err(ConditionsError(format!(
                        "observation range {r} must be positive and below 32768"
                    )))
                }
            })
            .collect::<Result<_, _>>()?;
        Ok(Adc { bits, full_scale })
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.full_scale.len()
    }

    /// The sensor frame for the observation `x`.
    ///
    /// With one full scale for every channel the frame carries the raw counts (the firmware
    /// reconstructs them). hil-link's ADC frame has one full scale per frame, so with
    /// per-channel ranges the plant sends the reconstructed levels as Q15.16; both use
    /// [`hil_link::adc`], so the controller sees the same values either way.
    pub fn sample(&self, x: &[f64]) -> Result<Observation, ConditionsError> {
        // f64 → f32 → Q15.16, the in-process fixed-point evaluation's conversion.
        let q = x.iter().map(|&v| q16_bits(v as f32));
        let Some(bits) = self.bits else {
            return Ok(Observation::Q16(q.collect()));
        };
        let adc = |e| ConditionsError(format!("ADC: {e}"));
        let uniform = self.full_scale.windows(2).all(|w| w[0] == w[1]);
        if uniform && let Some(&fs) = self.full_scale.first() {
            let counts = q
                .map(|v| hil_link::adc::from_q16(v, bits, fs))
                .collect::<Result<_, _>>()
                .map_err(adc)?;
            return Ok(Observation::Adc {
                bits,
                full_scale: fs,
                counts,
            });
        }
        let levels = q
            .zip(&self.full_scale)
            .map(|(v, &fs)| hil_link::adc::to_q16(hil_link::adc::from_q16(v, bits, fs)?, bits, fs))
            .collect::<Result<_, _>>()
            .map_err(adc)?;
        Ok(Observation::Q16(levels))
    }
}

impl Adc {
    /// The sensor values the controller reconstructs from `frame`, as f32 (exact: Q15.16 values
    /// are f32-representable below 2^8 in magnitude, and clipped levels are far below that).
    pub fn reconstructed(frame: &Observation) -> Result<Vec<f32>, ConditionsError> {
        let mut bits = heapless::Vec::<i32, { hil_link::MAX_OBS }>::new();
        frame
            .to_q16(&mut bits)
            .map_err(|e| ConditionsError(format!("ADC: {e}")))?;
        Ok(bits
            .iter()
            .map(|&b| Q16::from_bits(b).to_num::<f32>())
            .collect())
    }

    /// Whether the converter quantises (else the controller gets Q15.16 of the value as is).
    pub fn quantises(&self) -> bool {
        self.bits.is_some()
    }
}

/// The actuator stage: signed PWM with `bits` of resolution (sign-magnitude, as an H-bridge
/// driver), so the centre of the action bounds (the neutral command) is exactly representable.
#[derive(Clone, Debug, PartialEq)]
pub struct Pwm {
    bits: Option<u8>,
    centre: Vec<f64>,
    half: Vec<f64>,
}

impl Pwm {
    /// A PWM stage of `bits` (2..=16, `None` = unquantised) over the bounds `low..=high`.
    pub fn new(bits: Option<u8>, low: &[f32], high: &[f32]) -> Result<Self, ConditionsError> {
        if let Some(b) = bits
            && !(2..=16).contains(&b)
        {
            return Err(ConditionsError(format!(
                "--act-bits {b}: PWM resolution must be 2..=16 (0 = unquantised)"
            )));
        }
        Ok(Pwm {
            bits,
            centre: low
                .iter()
                .zip(high)
                .map(|(&l, &h)| 0.5 * (l as f64 + h as f64))
                .collect(),
            half: low
                .iter()
                .zip(high)
                .map(|(&l, &h)| 0.5 * (h as f64 - l as f64))
                .collect(),
        })
    }

    /// The command applied before the controller has answered: the centre of the bounds.
    pub fn neutral(&self) -> Vec<f32> {
        self.centre.iter().map(|&c| c as f32).collect()
    }

    /// The applied command for an f32 command (the trainer's actor): as is without a PWM
    /// stage, else through Q15.16 bits exactly as a deployed controller's command.
    pub fn command_f32(&self, action: &[f32]) -> Vec<f32> {
        match self.bits {
            None => action.to_vec(),
            Some(_) => self.command(&action.iter().map(|&a| q16_bits(a)).collect::<Vec<_>>()),
        }
    }

    /// The applied command for the controller's Q15.16 action bits.
    ///
    /// Counts run over ±(2^(bits−1) − 1), full scale at the action bounds, clipped there.
    pub fn command(&self, action_bits: &[i32]) -> Vec<f32> {
        action_bits
            .iter()
            .zip(self.centre.iter().zip(&self.half))
            .map(|(&b, (&c, &h))| {
                let Some(bits) = self.bits else {
                    // Unquantised: the Q15.16 value as the in-process fixed path uses it.
                    return Q16::from_bits(b).to_num::<f32>();
                };
                let a = b as f64 / 65536.0;
                let top = ((1u32 << (bits - 1)) - 1) as f64;
                let u = if h > 0.0 { (a - c) / h } else { 0.0 };
                let count = (u * top).round().clamp(-top, top);
                (c + count / top * h) as f32
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pwm_keeps_neutral_exact_and_clips_at_the_bounds() {
        let pwm = Pwm::new(Some(8), &[-1.0], &[1.0]).unwrap();
        assert_eq!(pwm.command(&[0]), vec![0.0]);
        assert_eq!(pwm.command(&[5 << 16]), vec![1.0]);
        assert_eq!(pwm.command(&[-(5 << 16)]), vec![-1.0]);
        let step = 1.0 / 127.0;
        let got = pwm.command(&[(0.3 * 65536.0) as i32])[0] as f64;
        assert!((got - 0.3).abs() <= step / 2.0 + 1e-6, "{got}");
        assert!(Pwm::new(Some(1), &[-1.0], &[1.0]).is_err());
    }

    #[test]
    fn adc_uniform_ranges_send_counts_and_mixed_ranges_send_levels() {
        let adc = Adc::new(Some(12), &[2.0, 2.0]).unwrap();
        assert!(matches!(
            adc.sample(&[0.5, -3.0]).unwrap(),
            Observation::Adc { bits: 12, .. }
        ));
        let adc = Adc::new(Some(12), &[1.0, 10.0]).unwrap();
        let Observation::Q16(v) = adc.sample(&[0.5, -30.0]).unwrap() else {
            panic!("mixed ranges send Q15.16 levels");
        };
        // A 12-bit step over ±1 is 1/2048; mid-rise levels are at most half a step off.
        assert!((v[0] as f64 / 65536.0 - 0.5).abs() <= 1.0 / 4096.0 + 1e-9);
        assert!(v[1] < -(9 << 16), "clipped at -full scale: {}", v[1]);
        assert!(Adc::new(Some(0), &[1.0]).is_err());
        assert!(Adc::new(Some(12), &[0.0]).is_err());
        assert!(Adc::new(Some(12), &[f64::NAN]).is_err());
    }
}
