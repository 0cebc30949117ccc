//! Integer-only tanh and exp for the fixed-point path, so cores without an FPU need no soft-float.

use crate::scalar::Q16;
use crate::tables::{EXP2_NEG_Q16, TANH_Q16};

/// tanh of a Q15.16 value: linear interpolation in a 1/128-step table over [0, 8), odd symmetry.
///
/// Absolute error ≤ 1 LSB (2^−16) plus table rounding; |x| ≥ 8 saturates to ±65535/65536.
#[inline]
pub fn tanh_q16(x: Q16) -> Q16 {
    let bits = x.to_bits();
    let mag = bits.unsigned_abs();
    let y = if mag >= 8 << 16 {
        TANH_Q16[1024] as u32
    } else {
        let i = (mag >> 9) as usize;
        let frac = mag & 0x1ff;
        let lo = TANH_Q16[i] as u32;
        let hi = TANH_Q16[i + 1] as u32;
        lo + (((hi - lo) * frac + 0x100) >> 9)
    };
    let y = y as i32;
    Q16::from_bits(if bits < 0 { -y } else { y })
}

/// log2(e) in Q2.16 for the base change exp(−q) = 2^(−q·log2 e).
const LOG2_E_Q16: i64 = 94548;

/// exp(−q) for q ≥ 0 in Q15.16 (negative q is treated as 0): 2^(−n−f) = (2^−f table) >> n.
#[inline]
pub fn exp_neg_q16(q: Q16) -> Q16 {
    let q = q.to_bits().max(0) as i64;
    let y = (q * LOG2_E_Q16) >> 16;
    let n = y >> 16;
    if n >= 17 {
        return Q16::ZERO;
    }
    let f = (y & 0xffff) as u32;
    let i = (f >> 8) as usize;
    let frac = f & 0xff;
    let lo = EXP2_NEG_Q16[i];
    let hi = EXP2_NEG_Q16[i + 1];
    // The table decreases, so interpolate downwards from `lo`.
    let m = lo - (((lo - hi) * frac + 0x80) >> 8);
    let r = if n == 0 { m } else { (m + (1 << (n - 1))) >> n };
    Q16::from_bits(r as i32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(x: f64) -> Q16 {
        Q16::from_bits((x * 65536.0).round() as i32)
    }

    #[test]
    fn tables_match_libm() {
        for (i, &v) in TANH_Q16.iter().enumerate() {
            let exact = libm::round(libm::tanh(i as f64 / 128.0) * 65536.0).min(65535.0);
            assert_eq!(v as f64, exact, "TANH_Q16[{i}]");
        }
        for (i, &v) in EXP2_NEG_Q16.iter().enumerate() {
            let exact = libm::round(libm::exp2(-(i as f64) / 256.0) * 65536.0);
            assert_eq!(v as f64, exact, "EXP2_NEG_Q16[{i}]");
        }
    }

    #[test]
    fn tanh_within_two_lsb_everywhere() {
        let mut worst = 0.0f64;
        let mut x = -10.0;
        while x < 10.0 {
            let got = tanh_q16(q(x)).to_num::<f64>();
            let exact = libm::tanh(q(x).to_num::<f64>());
            worst = worst.max((got - exact).abs());
            x += 0.000_37;
        }
        // Interpolation error h²/8·max|tanh''| = (1/128)²/8·0.77 ≈ 5.9e-6 < 0.4 LSB, plus rounding.
        assert!(worst <= 2.0 / 65536.0, "worst tanh error {worst}");
    }

    #[test]
    fn exp_neg_within_two_lsb_everywhere() {
        let mut worst = 0.0f64;
        let mut x = 0.0;
        while x < 20.0 {
            let got = exp_neg_q16(q(x)).to_num::<f64>();
            let exact = libm::exp(-q(x).to_num::<f64>());
            worst = worst.max((got - exact).abs());
            x += 0.000_53;
        }
        // log2(e) quantised to 2^-16 shifts the exponent by ≤ q·4e-6; with interpolation and
        // rounding the total stays under 2 LSB.
        assert!(worst <= 2.0 / 65536.0, "worst exp error {worst}");
        assert_eq!(exp_neg_q16(Q16::ZERO), Q16::ONE);
        assert_eq!(exp_neg_q16(q(-3.0)), Q16::ONE);
    }
}
