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
pub fn f32_to_fixed_bits(x: f32, frac: u32) -> i32 {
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
