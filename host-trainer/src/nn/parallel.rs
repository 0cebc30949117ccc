//! Splitting a batch's work over two cores so that the split changes no result: every helper
//! divides independent rows or neurons, never a sum.

/// Splits `rows` rows of two row-major buffers into `threads` contiguous parts run in parallel.
pub fn par_rows<F>(a: &[f32], a_width: usize, b: &mut [f32], b_width: usize, threads: usize, f: &F)
where
    F: Fn(&[f32], &mut [f32]) + Sync,
{
    let rows = b.len() / b_width.max(1);
    if threads <= 1 || rows < 2 {
        return f(a, b);
    }
    let half = rows / 2;
    let (a1, a2) = a.split_at(half * a_width);
    let (b1, b2) = b.split_at_mut(half * b_width);
    rayon::join(
        || par_rows(a1, a_width, b1, b_width, threads / 2, f),
        || par_rows(a2, a_width, b2, b_width, threads - threads / 2, f),
    );
}

/// Splits every per-timestep row at column `at`.
pub fn split_rows(rows: Vec<&[f32]>, at: usize) -> (Vec<&[f32]>, Vec<&[f32]>) {
    rows.into_iter().map(|r| r.split_at(at)).unzip()
}

/// Splits every per-timestep mutable row at column `at`.
pub fn split_rows_mut(rows: Vec<&mut [f32]>, at: usize) -> (Vec<&mut [f32]>, Vec<&mut [f32]>) {
    rows.into_iter().map(|r| r.split_at_mut(at)).unzip()
}

/// Runs `f` on `work`, or on its two halves on two threads; neurons are independent of each
/// other, so the split changes no result.
pub fn on_halves<W: Send>(
    work: W,
    width: usize,
    threads: usize,
    split: fn(W, usize) -> (W, W),
    f: fn(W),
) {
    if threads > 1 && width >= 64 {
        let (a, b) = split(work, width / 2);
        rayon::join(|| f(a), || f(b));
    } else {
        f(work);
    }
}
