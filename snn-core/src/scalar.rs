//! The two numeric paths: `f32` (the reference) and Q15.16 fixed point.

use fixed::types::I16F16;

/// Q15.16 fixed point: the fixed-point path's observation, state and action type.
pub type Q16 = I16F16;

/// Fraction bits of [`Q16`].
pub const Q16_FRAC: u32 = 16;

/// The arithmetic the neuron dynamics need, implemented once per numeric path.
pub trait Scalar: Copy + PartialOrd + Default {
    /// Zero.
    const ZERO: Self;
    /// Sum (saturating in fixed point).
    fn add(self, rhs: Self) -> Self;
    /// Difference (saturating in fixed point).
    fn sub(self, rhs: Self) -> Self;
    /// Product (fixed point: floor of the exact product, saturating).
    fn mul(self, rhs: Self) -> Self;
    /// `self · x` for a leak factor `self` in [0, 1] (checked when a model is loaded): equal to
    /// [`Scalar::mul`], but fixed point can skip the saturation, since |λ·x| ≤ |x|.
    #[inline(always)]
    fn decay(self, x: Self) -> Self {
        self.mul(x)
    }
    /// Converts a stored constant (round to nearest in fixed point; saturates).
    fn from_f32(x: f32) -> Self;
}

impl Scalar for f32 {
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn add(self, rhs: Self) -> Self {
        self + rhs
    }
    #[inline(always)]
    fn sub(self, rhs: Self) -> Self {
        self - rhs
    }
    #[inline(always)]
    fn mul(self, rhs: Self) -> Self {
        self * rhs
    }
    #[inline(always)]
    fn from_f32(x: f32) -> Self {
        x
    }
}

impl Scalar for Q16 {
    const ZERO: Self = Q16::ZERO;
    #[inline(always)]
    fn add(self, rhs: Self) -> Self {
        Q16::from_bits(self.to_bits().saturating_add(rhs.to_bits()))
    }
    #[inline(always)]
    fn sub(self, rhs: Self) -> Self {
        Q16::from_bits(self.to_bits().saturating_sub(rhs.to_bits()))
    }
    #[inline(always)]
    fn mul(self, rhs: Self) -> Self {
        let p = (self.to_bits() as i64 * rhs.to_bits() as i64) >> Q16_FRAC;
        Q16::from_bits(p.clamp(i32::MIN as i64, i32::MAX as i64) as i32)
    }
    #[inline(always)]
    fn decay(self, x: Self) -> Self {
        Q16::from_bits(((self.to_bits() as i64 * x.to_bits() as i64) >> Q16_FRAC) as i32)
    }
    #[inline]
    fn from_f32(x: f32) -> Self {
        Q16::from_bits(f32_to_fixed_bits(x, Q16_FRAC))
    }
}

/// `round(x · 2^frac)` saturated to i32 (NaN maps to 0); how every stored constant is quantised.
///
/// Rounds half away from zero, for `frac < 64`. Integer-only, so soft-float targets need no
/// f64 library: the result is that of the exact product, as the f64 computation
/// `libm::round(x as f64 * 2^frac)` gives it (every such product is exact in f64).
pub fn f32_to_fixed_bits(x: f32, frac: u32) -> i32 {
    let bits = x.to_bits();
    let negative = bits >> 31 != 0;
    let exp = ((bits >> 23) & 0xff) as i32;
    let frac_bits = bits & 0x7f_ffff;
    if exp == 0xff {
        return match (frac_bits, negative) {
            (0, false) => i32::MAX,
            (0, true) => i32::MIN,
            _ => 0,
        };
    }
    // |x| = mantissa · 2^(exp − 150), with the implicit bit for normal numbers.
    let (mantissa, exp) = if exp == 0 {
        (frac_bits as u64, -149)
    } else {
        ((frac_bits | 0x80_0000) as u64, exp - 150)
    };
    let k = exp + frac as i32;
    // The magnitude, capped once it is certain to saturate (mantissa < 2^24, so k ≥ 40 does).
    let magnitude = if mantissa == 0 {
        0
    } else if k >= 40 {
        u64::MAX
    } else if k >= 0 {
        mantissa << k
    } else if k >= -25 {
        let n = (-k) as u32;
        (mantissa + (1 << (n - 1))) >> n
    } else {
        // Below 2^-1: rounds to zero.
        0
    };
    if negative {
        if magnitude >= 1 << 31 {
            i32::MIN
        } else {
            -(magnitude as i64) as i32
        }
    } else if magnitude >= i32::MAX as u64 {
        i32::MAX
    } else {
        magnitude as i32
    }
}

/// Arithmetic shift right by `r` with round-half-up; shift left when `r` is negative.
#[inline(always)]
pub fn shift_round(x: i32, r: i32) -> i32 {
    if r > 0 {
        let half = 1i64 << (r - 1);
        ((x as i64 + half) >> r) as i32
    } else {
        (x as i64)
            .wrapping_shl((-r) as u32)
            .clamp(i32::MIN as i64, i32::MAX as i64) as i32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition the integer conversion must reproduce.
    fn via_f64(x: f32, frac: u32) -> i32 {
        let scaled = x as f64 * (1u64 << frac) as f64;
        if scaled.is_nan() {
            return 0;
        }
        let r = libm::round(scaled);
        if r >= i32::MAX as f64 {
            i32::MAX
        } else if r <= i32::MIN as f64 {
            i32::MIN
        } else {
            r as i32
        }
    }

    #[test]
    fn integer_conversion_equals_the_f64_definition() {
        let mut x = 0x9e37_79b9u32;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        };
        // Every exponent with edge mantissas (ties, neighbours of ties, extremes), both signs,
        // then random bit patterns.
        let mantissas = [
            0, 1, 2, 0x3f_ffff, 0x40_0000, 0x40_0001, 0x7f_fffe, 0x7f_ffff,
        ];
        let edges = (0..512u32).flat_map(|se| mantissas.map(|m| (se << 23) | m));
        let values: Vec<u32> = edges.chain((0..200_000).map(|_| next())).collect();
        for frac in [0, 8, 12, 16, 24, 31, 40, 63] {
            for &b in &values {
                let v = f32::from_bits(b);
                assert_eq!(
                    f32_to_fixed_bits(v, frac),
                    via_f64(v, frac),
                    "{v:e} ({b:#010x}), frac {frac}"
                );
            }
        }
        for v in [
            0.5f32,
            -0.5,
            1.5,
            -1.5,
            2.5,
            32767.99,
            -32768.0,
            32768.0,
            f32::MAX,
            f32::MIN,
        ] {
            assert_eq!(f32_to_fixed_bits(v, Q16_FRAC), via_f64(v, Q16_FRAC), "{v}");
        }
    }

    #[test]
    fn decay_equals_mul_for_factors_in_the_unit_interval() {
        let mut x = 0x1234_5678u32;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x as i32
        };
        let edges = [0, 1, -1, i32::MAX, i32::MIN, 1 << 16, -(1 << 16)];
        let values: Vec<i32> = edges.into_iter().chain((0..2000).map(|_| next())).collect();
        for lambda in [0, 1, 0x8000, 0xc000, 65_470, 1 << 16] {
            let l = Q16::from_bits(lambda);
            for &v in &values {
                let v = Q16::from_bits(v);
                assert_eq!(l.decay(v), l.mul(v), "λ = {lambda}, v = {v}");
            }
        }
    }
}
