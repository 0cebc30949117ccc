//! Products with binary spike matrices: row sums in the deployed event order and sparse weight
//! gradients, with AVX2/AVX-512 variants picked at run time.
//!
//! The spiking actor's currents `I = b + S·Wᵀ` are summed here exactly as snn-core's event kernel
//! sums them, so the trainer's f32 actor equals the deployed one bit for bit; the dense
//! alternative is the GEMM of [`super::gemm`].

use super::parallel::par_rows;

/// `dst (cols × rows) = srcᵀ` for a row-major `src (rows × cols)`.
pub fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    const B: usize = 32;
    for r0 in (0..rows).step_by(B) {
        for c0 in (0..cols).step_by(B) {
            for r in r0..(r0 + B).min(rows) {
                for c in c0..(c0 + B).min(cols) {
                    dst[c * rows + r] = src[r * cols + c];
                }
            }
        }
    }
}

/// `I = b + S·Wᵀ` for binary spikes S: each row adds the rows of `Wᵀ` of its active inputs.
///
/// The sum runs from zero in input order and the bias is added last, as snn-core's event kernel
/// does, so the trainer's currents equal the deployed f32 actor's bit for bit.
pub fn spike_forward(
    s: &[f32],
    n_in: usize,
    w_t: &[f32],
    bias: &[f32],
    out: &mut [f32],
    threads: usize,
) {
    let n_out = bias.len();
    par_rows(s, n_in, out, n_out, threads, &|s, out| {
        let mut active = vec![0usize; n_in];
        for (srow, orow) in s.chunks_exact(n_in).zip(out.chunks_exact_mut(n_out)) {
            // Branch-free: at 20-50 % firing a branch per input mispredicts a quarter of the time.
            let mut count = 0;
            for (j, &x) in srow.iter().enumerate() {
                debug_assert!(x == 0.0 || x == 1.0, "spike_forward needs binary spikes");
                active[count] = j * n_out;
                count += usize::from(x != 0.0);
            }
            sum_rows(w_t, &active[..count], bias, orow);
        }
    });
}

/// Columns one register-held accumulator block covers (four AVX-512 or eight AVX2 registers).
const BLOCK: usize = 64;

/// `out[c] = Σ_i m[offsets[i] + c] + add[c]`, summed from zero in the order of `offsets`.
///
/// Each block of [`BLOCK`] columns stays in registers while the rows stream past, so a row costs
/// one load and one add per vector instead of a load, an add and a store of the output.
#[inline]
pub fn sum_rows(m: &[f32], offsets: &[usize], add: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { sum_rows_avx512(m, offsets, add, out) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { sum_rows_avx2(m, offsets, add, out) };
        }
    }
    sum_rows_generic(m, offsets, add, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn sum_rows_avx512(m: &[f32], offsets: &[usize], add: &[f32], out: &mut [f32]) {
    sum_rows_generic(m, offsets, add, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sum_rows_avx2(m: &[f32], offsets: &[usize], add: &[f32], out: &mut [f32]) {
    sum_rows_generic(m, offsets, add, out);
}

#[inline(always)]
fn sum_rows_generic(m: &[f32], offsets: &[usize], add: &[f32], out: &mut [f32]) {
    let n = out.len();
    let mut c0 = 0;
    while c0 + BLOCK <= n {
        let mut acc = [0.0f32; BLOCK];
        for &o in offsets {
            let row: &[f32; BLOCK] = m[o + c0..o + c0 + BLOCK].try_into().expect("block");
            for (a, &x) in acc.iter_mut().zip(row) {
                *a += x;
            }
        }
        for ((y, a), &b) in out[c0..c0 + BLOCK].iter_mut().zip(acc).zip(&add[c0..]) {
            *y = a + b;
        }
        c0 += BLOCK;
    }
    if c0 < n {
        let w = n - c0;
        let mut acc = [0.0f32; BLOCK];
        for &o in offsets {
            for (a, &x) in acc[..w].iter_mut().zip(&m[o + c0..o + n]) {
                *a += x;
            }
        }
        for ((y, a), &b) in out[c0..].iter_mut().zip(acc).zip(&add[c0..]) {
            *y = a + b;
        }
    }
}

/// `acc += alpha · x` elementwise, with AVX2 where the CPU has it.
#[inline]
pub fn axpy(acc: &mut [f32], alpha: f32, x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { axpy_avx2(acc, alpha, x) };
        }
    }
    acc.iter_mut().zip(x).for_each(|(a, &b)| *a += alpha * b);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn axpy_avx2(acc: &mut [f32], alpha: f32, x: &[f32]) {
    acc.iter_mut().zip(x).for_each(|(a, &b)| *a += alpha * b);
}

/// `dWᵀ = Sᵀ·dI` for sparse S (rows × n_in) and dI (rows × n_out), into `g_t` (n_in × n_out).
///
/// Only nonzero spikes cost work: each input's gradient row sums the `dI` rows in which it
/// fired, in row order. Threads split the inputs j, so each owns a block of rows of `g_t`.
pub fn spike_weight_grad(s: &[f32], n_in: usize, d_i: &[f32], g_t: &mut [f32], threads: usize) {
    let n_out = g_t.len() / n_in;
    // The rows each input fired in, as offsets into dI.
    let mut fired: Vec<Vec<usize>> = vec![Vec::new(); n_in];
    let mut binary = true;
    for (b, srow) in s.chunks_exact(n_in).enumerate() {
        for (j, &x) in srow.iter().enumerate() {
            if x != 0.0 {
                binary &= x == 1.0;
                fired[j].push(b * n_out);
            }
        }
    }
    let zero = vec![0.0f32; n_out];
    let block = |j0: usize, g: &mut [f32]| {
        for (j, grow) in g.chunks_exact_mut(n_out).enumerate() {
            if binary {
                sum_rows(d_i, &fired[j0 + j], &zero, grow);
            } else {
                // The gradient check feeds clamp spikes in [0, 1]: weight each row by its spike.
                grow.fill(0.0);
                for &o in &fired[j0 + j] {
                    axpy(grow, s[o / n_out * n_in + j0 + j], &d_i[o..o + n_out]);
                }
            }
        }
    };
    if threads <= 1 || n_in < 2 {
        block(0, g_t);
    } else {
        let half = n_in / 2;
        let (lo, hi) = g_t.split_at_mut(half * n_out);
        rayon::join(|| block(0, lo), || block(half, hi));
    }
}
