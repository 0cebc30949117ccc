//! The integer ADC model shared by the plant (quantiser) and the firmware (reconstruction).
//!
//! A `bits`-bit converter spans `[-full_scale, +full_scale]` (Q15.16) with a mid-rise
//! characteristic: count `k` stands for the centre of its step,
//! `full_scale · (2k + 1 − 2^bits) / 2^bits`, so the levels are symmetric about zero.

use serde::{Deserialize, Serialize};

/// Why an ADC sample cannot be converted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
pub enum AdcError {
    /// Resolution outside 1..=16 bits.
    #[error("ADC resolution {0} bits is outside 1..=16")]
    Bits(u8),
    /// Full scale not positive.
    #[error("ADC full scale {0} (Q16 bits) is not positive")]
    FullScale(i32),
    /// A count at or above 2^bits.
    #[error("ADC count {count} does not fit {bits} bits")]
    Count {
        /// The count received.
        count: u16,
        /// The converter's resolution.
        bits: u8,
    },
}

fn check(bits: u8, full_scale: i32) -> Result<(), AdcError> {
    if !(1..=16).contains(&bits) {
        return Err(AdcError::Bits(bits));
    }
    if full_scale <= 0 {
        return Err(AdcError::FullScale(full_scale));
    }
    Ok(())
}

/// The Q15.16 value (as bits) that count `count` of a `bits`-bit converter stands for.
pub fn to_q16(count: u16, bits: u8, full_scale: i32) -> Result<i32, AdcError> {
    check(bits, full_scale)?;
    let levels = 1i64 << bits;
    if count as i64 >= levels {
        return Err(AdcError::Count { count, bits });
    }
    // Division truncating towards zero keeps the levels exactly symmetric about zero; levels is
    // 2^bits, so it is a shift of the magnitude (no 64-bit division routine on the MCU).
    let p = (2 * count as i64 + 1 - levels) * full_scale as i64;
    let v = if p >= 0 { p >> bits } else { -((-p) >> bits) };
    Ok(v as i32)
}

/// The count a `bits`-bit converter reads for the Q15.16 value `x` (clipped at full scale).
pub fn from_q16(x: i32, bits: u8, full_scale: i32) -> Result<u16, AdcError> {
    check(bits, full_scale)?;
    let levels = 1i64 << bits;
    let k = (x as i64 + full_scale as i64) * levels / (2 * full_scale as i64);
    Ok(k.clamp(0, levels - 1) as u16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_symmetric_and_round_trip() {
        let fs = 3 << 16;
        for bits in [1u8, 8, 12, 16] {
            let top = ((1u32 << bits) - 1) as u16;
            for k in [0, top / 3, top / 2, top] {
                let x = to_q16(k, bits, fs).unwrap();
                assert_eq!(to_q16(top - k, bits, fs).unwrap(), -x);
                assert_eq!(from_q16(x, bits, fs).unwrap(), k);
            }
        }
    }

    #[test]
    fn the_shift_is_the_truncating_division() {
        for bits in 1..=16u8 {
            let levels = 1i64 << bits;
            let step = (levels / 97).max(1) as usize;
            for fs in [1, 3, 1 << 16, 10 << 16, 12345, i32::MAX] {
                for k in (0..levels).step_by(step).chain([levels - 1]) {
                    let want = ((2 * k + 1 - levels) * fs as i64 / levels) as i32;
                    assert_eq!(to_q16(k as u16, bits, fs).unwrap(), want, "{k} {bits} {fs}");
                }
            }
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert_eq!(to_q16(0, 0, 1), Err(AdcError::Bits(0)));
        assert_eq!(to_q16(0, 17, 1), Err(AdcError::Bits(17)));
        assert_eq!(to_q16(0, 8, 0), Err(AdcError::FullScale(0)));
        assert_eq!(
            to_q16(256, 8, 1),
            Err(AdcError::Count {
                count: 256,
                bits: 8
            })
        );
        assert_eq!(from_q16(i32::MAX, 8, 1 << 16).unwrap(), 255);
        assert_eq!(from_q16(i32::MIN, 8, 1 << 16).unwrap(), 0);
    }
}
