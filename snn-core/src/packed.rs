//! Packed i16 accumulation for the event kernel (`dsp` feature): two neurons per 32-bit word.
//!
//! # Overflow argument
//!
//! For neuron `k` the event kernel computes `S_k = Σ_{j∈P} w_jk`, where `P` is the set of
//! presynaptic neurons that spiked in this timestep; each appears at most once, because the spike
//! lists hold each index once. Every such subset sum, and every partial sum on the way, lies in
//! `[N_k, P_k]` with `N_k = Σ_j min(w_jk, 0)` and `P_k = Σ_j max(w_jk, 0)`. [`fits_i16`] checks,
//! once when an actor is built, that `−32768 ≤ N_k` and `P_k ≤ 32767` for every neuron of the layer.
//! Then no 16-bit lane can overflow: SADD16 / SXTAB16 add lanes modulo 2^16 with no carry between
//! them, so each lane holds `S_k` exactly and sign-extending it gives the i32 kernel's sum bit for
//! bit. A layer that fails the check keeps the i32 kernel. For i8 weights (|w| ≤ 128) every layer
//! with fan-in ≤ 256 passes whatever its weights; i16 weights pass only when they are small or
//! sparse enough.
//!
//! # Propagation
//!
//! Neurons are taken in blocks of 8 (then 4) whose packed sums stay in registers while the loop
//! runs over the spike list: per spike, one row address and two (i8) or four (i16) word loads
//! feed 4 SXTAB16 / SADD16. The accumulators never touch memory until the block is done. On ARM the
//! loop is inline assembly (ARMv7E-M DSP instructions, so the feature needs a Cortex-M4/M7 class
//! target); elsewhere the same lanes are computed in portable Rust, which the host tests run.
//! Weight words are loaded without alignment requirements (plain LDR, which ARMv7-M allows and
//! which the compiler also emits for these targets), so rows of any width are handled.

use crate::model::Weights;

/// Whether every weighted spike sum of the layer provably fits an i16 (see the module docs).
pub(crate) fn fits_i16(weights: &Weights<'_>, outputs: usize) -> bool {
    match *weights {
        Weights::I16 { w, .. } => bounded(w, outputs),
        Weights::I8 { w, .. } => bounded(w, outputs),
        Weights::F32(_) => false,
    }
}

fn bounded<T: Copy + Into<i32>>(w: &[T], n: usize) -> bool {
    if n == 0 {
        return false;
    }
    (0..n).all(|k| {
        // |w| ≤ 2^15 and fan-in ≤ MAX_WIDTH = 2^13, so these i32 sums cannot overflow.
        let (mut neg, mut pos) = (0i32, 0i32);
        for &x in w.iter().skip(k).step_by(n) {
            let x: i32 = x.into();
            if x < 0 {
                neg += x;
            } else {
                pos += x;
            }
        }
        neg >= i16::MIN as i32 && pos <= i16::MAX as i32
    })
}

/// Sets `acc[k] = Σ_{j∈spikes} w[j·n + k]` for `k < n`, after [`fits_i16`] passed for `w`.
///
/// Panics (as indexing would) if a spike index is outside the weight matrix.
pub(crate) fn sum_rows<T: Lanes>(w: &[T], n: usize, spikes: &[u16], acc: &mut [i32]) {
    let acc = &mut acc[..n];
    let rows = w.len().checked_div(n).unwrap_or(0);
    // The blocks read rows without bounds checks, so every index is checked here, once per call.
    assert!(
        spikes.iter().all(|&j| (j as usize) < rows),
        "spike index outside the weight matrix"
    );
    if spikes.is_empty() {
        acc.fill(0);
        return;
    }
    let mut chunks = acc.chunks_exact_mut(8);
    for (b, out) in (&mut chunks).enumerate() {
        // SAFETY: spikes is non-empty, every j < rows and 8·b + 8 ≤ n, so all reads are in `w`.
        T::unpack(&unsafe { T::block::<4>(w, n, 8 * b, spikes) }, out);
    }
    let rest = chunks.into_remainder();
    let done = n - rest.len();
    let (quad, tail) = rest.split_at_mut(rest.len() & !3);
    if !quad.is_empty() {
        // SAFETY: as above, with done + 4 ≤ n.
        T::unpack(&unsafe { T::block::<2>(w, n, done, spikes) }, quad);
    }
    let first = n - tail.len();
    for (k, a) in tail.iter_mut().enumerate() {
        *a = spikes
            .iter()
            .map(|&j| w[j as usize * n + first + k].into())
            .sum();
    }
}

/// A weight type with a packed block kernel.
pub(crate) trait Lanes: Copy + Into<i32> {
    /// Packed lane sums of neurons `first..first + 2·WORDS` over the rows in `spikes`.
    ///
    /// # Safety
    /// `spikes` is non-empty, every index is a row of `w` (rows of `n`), `first + 2·WORDS ≤ n`.
    unsafe fn block<const WORDS: usize>(
        w: &[Self],
        n: usize,
        first: usize,
        spikes: &[u16],
    ) -> [u32; WORDS];
    /// Spreads packed words back to one i32 per neuron, in neuron order.
    fn unpack(words: &[u32], out: &mut [i32]);
}

impl Lanes for i8 {
    #[inline(always)]
    unsafe fn block<const WORDS: usize>(
        w: &[i8],
        n: usize,
        first: usize,
        spikes: &[u16],
    ) -> [u32; WORDS] {
        // SAFETY: same contract.
        unsafe { block_i8::<WORDS>(w, n, first, spikes) }
    }

    /// SXTAB16 packs bytes 0/2 of a weight word into one accumulator and bytes 1/3 (ROR #8) into
    /// the next, so each 4-neuron group is spread over two words as (k, k+2) and (k+1, k+3).
    #[inline(always)]
    fn unpack(words: &[u32], out: &mut [i32]) {
        for (pair, o) in words.chunks_exact(2).zip(out.chunks_exact_mut(4)) {
            let (k0, k2) = lanes(pair[0]);
            let (k1, k3) = lanes(pair[1]);
            o.copy_from_slice(&[k0, k1, k2, k3]);
        }
    }
}

impl Lanes for i16 {
    #[inline(always)]
    unsafe fn block<const WORDS: usize>(
        w: &[i16],
        n: usize,
        first: usize,
        spikes: &[u16],
    ) -> [u32; WORDS] {
        // SAFETY: same contract.
        unsafe { block_i16::<WORDS>(w, n, first, spikes) }
    }

    /// SADD16 keeps neighbours together: word m holds neurons (2m, 2m+1).
    #[inline(always)]
    fn unpack(words: &[u32], out: &mut [i32]) {
        for (&x, o) in words.iter().zip(out.chunks_exact_mut(2)) {
            let (lo, hi) = lanes(x);
            o.copy_from_slice(&[lo, hi]);
        }
    }
}

/// Low and high lanes of a packed word, sign-extended.
#[inline(always)]
fn lanes(x: u32) -> (i32, i32) {
    (x as i16 as i32, x as i32 >> 16)
}

/// One spike of an 8-neuron i8 block: row address, two weight words, four SXTAB16.
#[cfg(all(feature = "dsp", target_arch = "arm"))]
macro_rules! step_i8x8 {
    () => {
        concat!(
            "ldrh {j}, [{s}], #2\n",
            "mla {j}, {j}, {n}, {base}\n",
            "ldr {x}, [{j}]\n",
            "ldr {j}, [{j}, #4]\n",
            "sxtab16 {a0}, {a0}, {x}\n",
            "sxtab16 {a1}, {a1}, {x}, ror #8\n",
            "sxtab16 {a2}, {a2}, {j}\n",
            "sxtab16 {a3}, {a3}, {j}, ror #8\n",
        )
    };
}

/// One spike of a 4-neuron i8 block.
#[cfg(all(feature = "dsp", target_arch = "arm"))]
macro_rules! step_i8x4 {
    () => {
        concat!(
            "ldrh {j}, [{s}], #2\n",
            "mla {j}, {j}, {n}, {base}\n",
            "ldr {x}, [{j}]\n",
            "sxtab16 {a0}, {a0}, {x}\n",
            "sxtab16 {a1}, {a1}, {x}, ror #8\n",
        )
    };
}

/// One spike of an 8-neuron i16 block: row address, four weight words, four SADD16.
#[cfg(all(feature = "dsp", target_arch = "arm"))]
macro_rules! step_i16x8 {
    () => {
        concat!(
            "ldrh {j}, [{s}], #2\n",
            "mla {j}, {j}, {n}, {base}\n",
            "ldr {x}, [{j}]\n",
            "sadd16 {a0}, {a0}, {x}\n",
            "ldr {x}, [{j}, #4]\n",
            "sadd16 {a1}, {a1}, {x}\n",
            "ldr {x}, [{j}, #8]\n",
            "sadd16 {a2}, {a2}, {x}\n",
            "ldr {j}, [{j}, #12]\n",
            "sadd16 {a3}, {a3}, {j}\n",
        )
    };
}

/// One spike of a 4-neuron i16 block.
#[cfg(all(feature = "dsp", target_arch = "arm"))]
macro_rules! step_i16x4 {
    () => {
        concat!(
            "ldrh {j}, [{s}], #2\n",
            "mla {j}, {j}, {n}, {base}\n",
            "ldr {x}, [{j}]\n",
            "ldr {j}, [{j}, #4]\n",
            "sadd16 {a0}, {a0}, {x}\n",
            "sadd16 {a1}, {a1}, {j}\n",
        )
    };
}

/// Runs `$step` once per spike (one step first if the count is odd, then pairs per loop turn, so
/// the loop's compare and branch are paid once per two spikes), over the accumulators given.
///
/// Every asm block reads only weight words at row `j`, offset `first`, for `j` in `spikes`, which
/// the caller guarantees are inside `w`, and writes nothing but registers.
#[cfg(all(feature = "dsp", target_arch = "arm"))]
macro_rules! spike_loop {
    ($step:ident, $spikes:expr, $n:expr, $base:expr, $($a:ident),+) => {{
        let spikes: &[u16] = $spikes;
        let mut s = spikes.as_ptr();
        // SAFETY: one past the last element of `spikes`.
        let end = unsafe { s.add(spikes.len()) };
        if spikes.len() % 2 == 1 {
            // SAFETY: see the macro's docs; `s` points at the first spike.
            unsafe {
                core::arch::asm!(
                    $step!(),
                    s = inout(reg) s,
                    n = in(reg) $n,
                    base = in(reg) $base,
                    j = out(reg) _,
                    x = out(reg) _,
                    $($a = inout(reg) $a,)+
                    options(pure, readonly, nostack),
                );
            }
        }
        if s != end {
            // SAFETY: see the macro's docs; an even number of spikes is left from `s` to `end`.
            unsafe {
                core::arch::asm!(
                    "2:",
                    $step!(),
                    $step!(),
                    "cmp {s}, {end}",
                    "bne 2b",
                    s = inout(reg) s => _,
                    end = in(reg) end,
                    n = in(reg) $n,
                    base = in(reg) $base,
                    j = out(reg) _,
                    x = out(reg) _,
                    $($a = inout(reg) $a,)+
                    options(pure, readonly, nostack),
                );
            }
        }
    }};
}

/// Packed sums of neurons `first..first + 2·WORDS` (i8 weights, SXTAB16 lane order).
///
/// # Safety
/// `spikes` is non-empty, every index is a row of `w` (rows of `n`), and `first + 2·WORDS ≤ n`.
#[cfg(all(feature = "dsp", target_arch = "arm"))]
#[inline(always)]
unsafe fn block_i8<const WORDS: usize>(
    w: &[i8],
    n: usize,
    first: usize,
    spikes: &[u16],
) -> [u32; WORDS] {
    let (mut a0, mut a1, mut a2, mut a3) = (0u32, 0u32, 0u32, 0u32);
    // SAFETY: first < n ≤ w.len() per the caller's contract.
    let base = unsafe { w.as_ptr().add(first) };
    if WORDS == 4 {
        spike_loop!(step_i8x8, spikes, n, base, a0, a1, a2, a3);
    } else {
        spike_loop!(step_i8x4, spikes, n, base, a0, a1);
    }
    let all = [a0, a1, a2, a3];
    core::array::from_fn(|i| all[i])
}

/// Packed sums of neurons `first..first + 2·WORDS` (i16 weights, SADD16 lane order).
///
/// # Safety
/// `spikes` is non-empty, every index is a row of `w` (rows of `n`), and `first + 2·WORDS ≤ n`.
#[cfg(all(feature = "dsp", target_arch = "arm"))]
#[inline(always)]
unsafe fn block_i16<const WORDS: usize>(
    w: &[i16],
    n: usize,
    first: usize,
    spikes: &[u16],
) -> [u32; WORDS] {
    let (mut a0, mut a1, mut a2, mut a3) = (0u32, 0u32, 0u32, 0u32);
    // SAFETY: first < n ≤ w.len() per the caller's contract.
    let base = unsafe { w.as_ptr().add(first) };
    // Row stride in bytes.
    let stride = 2 * n;
    if WORDS == 4 {
        spike_loop!(step_i16x8, spikes, stride, base, a0, a1, a2, a3);
    } else {
        spike_loop!(step_i16x4, spikes, stride, base, a0, a1);
    }
    let all = [a0, a1, a2, a3];
    core::array::from_fn(|i| all[i])
}

/// Portable SXTAB16: adds the sign-extended bytes 0 and 2 of `x` to the two lanes of `a`.
#[cfg(not(all(feature = "dsp", target_arch = "arm")))]
fn sxtab16(a: u32, x: u32) -> u32 {
    let lo = (a as u16).wrapping_add(x as u8 as i8 as i16 as u16);
    let hi = ((a >> 16) as u16).wrapping_add((x >> 16) as u8 as i8 as i16 as u16);
    (hi as u32) << 16 | lo as u32
}

/// Portable SADD16: lane-wise wrapping i16 addition.
#[cfg(not(all(feature = "dsp", target_arch = "arm")))]
fn sadd16(a: u32, x: u32) -> u32 {
    let lo = (a as u16).wrapping_add(x as u16);
    let hi = ((a >> 16) as u16).wrapping_add((x >> 16) as u16);
    (hi as u32) << 16 | lo as u32
}

/// Portable twin of the ARM block (same lanes, same wrapping), for hosts and tests.
///
/// # Safety
/// None needed (indexing is checked); `unsafe` only to share the ARM block's signature.
#[cfg(not(all(feature = "dsp", target_arch = "arm")))]
unsafe fn block_i8<const WORDS: usize>(
    w: &[i8],
    n: usize,
    first: usize,
    spikes: &[u16],
) -> [u32; WORDS] {
    let mut a = [0u32; WORDS];
    for &j in spikes {
        let row = &w[j as usize * n + first..][..2 * WORDS];
        for (pair, q) in a.chunks_exact_mut(2).zip(row.chunks_exact(4)) {
            let x = u32::from_le_bytes([q[0] as u8, q[1] as u8, q[2] as u8, q[3] as u8]);
            pair[0] = sxtab16(pair[0], x);
            pair[1] = sxtab16(pair[1], x.rotate_right(8));
        }
    }
    a
}

/// Portable twin of the ARM block (same lanes, same wrapping), for hosts and tests.
///
/// # Safety
/// None needed (indexing is checked); `unsafe` only to share the ARM block's signature.
#[cfg(not(all(feature = "dsp", target_arch = "arm")))]
unsafe fn block_i16<const WORDS: usize>(
    w: &[i16],
    n: usize,
    first: usize,
    spikes: &[u16],
) -> [u32; WORDS] {
    let mut a = [0u32; WORDS];
    for &j in spikes {
        let row = &w[j as usize * n + first..][..2 * WORDS];
        for (acc, q) in a.iter_mut().zip(row.chunks_exact(2)) {
            *acc = sadd16(*acc, (q[1] as u16 as u32) << 16 | q[0] as u16 as u32);
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(w: &[i32], n: usize, spikes: &[u16]) -> Vec<i32> {
        (0..n)
            .map(|k| spikes.iter().map(|&j| w[j as usize * n + k]).sum())
            .collect()
    }

    #[test]
    fn packed_sums_equal_i32_sums_for_every_width() {
        let inputs = 40usize;
        for n in 1..=21 {
            let w8: Vec<i8> = (0..inputs * n)
                .map(|i| ((i * 37 + n * 11) % 255) as i16 as i8)
                .collect();
            let w16: Vec<i16> = w8.iter().map(|&x| x as i16 * 97).collect();
            let spikes: Vec<u16> = (0..inputs as u16).filter(|j| j % 3 != 1).collect();
            let want8 = reference(
                &w8.iter().map(|&x| x as i32).collect::<Vec<_>>(),
                n,
                &spikes,
            );
            let want16 = reference(
                &w16.iter().map(|&x| x as i32).collect::<Vec<_>>(),
                n,
                &spikes,
            );
            let mut acc = vec![7i32; n];
            sum_rows(&w8, n, &spikes, &mut acc);
            assert_eq!(acc, want8, "i8, n = {n}");
            if fits_i16(&Weights::I16 { w: &w16, shift: 0 }, n) {
                sum_rows(&w16, n, &spikes, &mut acc);
                assert_eq!(acc, want16, "i16, n = {n}");
            }
            sum_rows(&w8, n, &[], &mut acc);
            assert!(acc.iter().all(|&a| a == 0));
        }
    }

    #[test]
    fn partial_sums_may_wrap_when_the_total_fits() {
        // 20000 + 20000 wraps an i16 lane on the way, but the total 20000 fits: still exact.
        let w: [i16; 5] = [20000, 20000, -20000, -20000, 20000];
        assert!(!fits_i16(&Weights::I16 { w: &w, shift: 0 }, 1));
        let mut acc = [0i32; 1];
        sum_rows(&w, 1, &[0, 1, 2, 3, 4], &mut acc);
        assert_eq!(acc, [20000]);
    }

    #[test]
    fn bound_is_per_neuron_and_per_sign() {
        // Neuron 0: positive parts 32767 (fits); neuron 1: negative parts −32769 (does not).
        let w: [i16; 4] = [32767, -16385, -5, -16384];
        assert!(!fits_i16(&Weights::I16 { w: &w, shift: 0 }, 2));
        let w: [i16; 4] = [32767, -16384, -5, -16384];
        assert!(fits_i16(&Weights::I16 { w: &w, shift: 0 }, 2));
        // i8 with fan-in 256 fits whatever the weights are.
        let w = [i8::MIN; 256];
        assert!(fits_i16(&Weights::I8 { w: &w, shift: 0 }, 1));
        let w = [i8::MIN; 257];
        assert!(!fits_i16(&Weights::I8 { w: &w, shift: 0 }, 1));
    }
}
