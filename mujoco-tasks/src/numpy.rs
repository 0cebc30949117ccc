//! NumPy's summation order, so that reward terms round exactly as gymnasium's do.

use std::ops::Add;

/// `np.sum` of `n` values `value(0..n)`: the ufunc's identity 0 plus NumPy's pairwise sum
/// (`@TYPE@_pairwise_sum` in numpy/_core/src/umath/loops_utils.h.src).
pub(crate) fn np_sum<T>(n: usize, value: &impl Fn(usize) -> T) -> T
where
    T: Copy + Add<Output = T> + From<u8>,
{
    T::from(0) + pairwise_sum(0, n, value)
}

/// NumPy's pairwise sum of `value(start..start + n)`.
fn pairwise_sum<T>(start: usize, n: usize, value: &impl Fn(usize) -> T) -> T
where
    T: Copy + Add<Output = T> + From<u8>,
{
    const BLOCK: usize = 128;
    if n < 8 {
        (start..start + n).fold(T::from(0), |acc, i| acc + value(i))
    } else if n <= BLOCK {
        // Eight interleaved accumulators, combined as a tree, then the tail added one by one.
        let mut r: [T; 8] = std::array::from_fn(|j| value(start + j));
        let whole = n - n % 8;
        for base in (8..whole).step_by(8) {
            for (j, acc) in r.iter_mut().enumerate() {
                *acc = *acc + value(start + base + j);
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for i in whole..n {
            res = res + value(start + i);
        }
        res
    } else {
        let half = n / 2;
        let half = half - half % 8;
        pairwise_sum(start, half, value) + pairwise_sum(start + half, n - half, value)
    }
}

/// `weight * np.sum(np.square(action))` for a float32 action: NumPy 2 (NEP 50) keeps the whole
/// expression in float32, the Python float weight included.
pub(crate) fn ctrl_cost(weight: f64, action: &[f32]) -> f32 {
    (weight as f32) * np_sum(action.len(), &|i| action[i] * action[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequential_below_eight() {
        let v = [1e8f32, 1.0, -1e8, 1.0];
        // Left to right: (1e8 + 1) rounds back to 1e8.
        assert_eq!(np_sum(v.len(), &|i| v[i]), 1.0);
    }

    #[test]
    fn tree_of_eight() {
        let v = [1e8f32, 1.0, -1e8, 1.0, 0.0, 0.0, 0.0, 0.0];
        // ((1e8 + 1) + (-1e8 + 1)) = 1e8 + -1e8 = 0 in f32.
        assert_eq!(np_sum(v.len(), &|i| v[i]), 0.0);
    }

    #[test]
    fn long_sums_match_plain_sum_on_exact_values() {
        for n in [0usize, 1, 7, 8, 9, 84, 128, 129, 300, 1000] {
            let s: f64 = np_sum(n, &|i| i as f64);
            assert_eq!(s, (n * n.saturating_sub(1) / 2) as f64, "n = {n}");
        }
    }
}
