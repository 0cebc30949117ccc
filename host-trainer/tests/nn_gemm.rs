//! The `gemm`-crate kernel against a naive f64 product, for every transpose combination and scaling.

use host_trainer::nn::{Dims, Gemm, GemmEngine, MatRef, Op};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Element (i, j) of op(X) for X stored row-major with `cols` columns.
fn at(x: &[f32], op: Op, cols: usize, i: usize, j: usize) -> f64 {
    f64::from(match op {
        Op::N => x[i * cols + j],
        Op::T => x[j * cols + i],
    })
}

fn check(
    kernel: &GemmEngine,
    dims: Dims,
    ops: (Op, Op),
    alpha: f32,
    beta: f32,
    rng: &mut ChaCha8Rng,
) {
    let Dims { m, n, k } = dims;
    let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
    let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let c0: Vec<f32> = if beta == 0.0 {
        vec![f32::NAN; m * n]
    } else {
        (0..m * n).map(|_| rng.random_range(-1.0..1.0)).collect()
    };
    let a_cols = if ops.0 == Op::N { k } else { m };
    let b_cols = if ops.1 == Op::N { n } else { k };
    let mut c = c0.clone();
    kernel.gemm(
        dims,
        MatRef {
            data: &a,
            op: ops.0,
        },
        MatRef {
            data: &b,
            op: ops.1,
        },
        &mut c,
        alpha,
        beta,
    );
    for i in 0..m {
        for j in 0..n {
            let dot: f64 = (0..k)
                .map(|p| at(&a, ops.0, a_cols, i, p) * at(&b, ops.1, b_cols, p, j))
                .sum();
            let old = if beta == 0.0 {
                0.0
            } else {
                f64::from(beta) * f64::from(c0[i * n + j])
            };
            let want = f64::from(alpha) * dot + old;
            let got = f64::from(c[i * n + j]);
            // f32 accumulation of k terms of magnitude ≤ 1: error well below 1e-6·k.
            assert!(
                (got - want).abs() <= 1e-6 * (k as f64 + 1.0),
                "{dims:?} {ops:?} a={alpha} b={beta} C[{i},{j}] = {got}, want {want}"
            );
        }
    }
}

#[test]
fn kernel_matches_naive_product_for_all_layouts() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let ops = [
        (Op::N, Op::N),
        (Op::N, Op::T),
        (Op::T, Op::N),
        (Op::T, Op::T),
    ];
    let shapes = [
        Dims { m: 7, n: 5, k: 3 },
        Dims { m: 1, n: 9, k: 4 },
        Dims { m: 33, n: 1, k: 17 },
        Dims {
            m: 64,
            n: 70,
            k: 129,
        },
    ];
    for kernel in [GemmEngine::SEQUENTIAL, GemmEngine::rayon(2)] {
        for &dims in &shapes {
            for &op in &ops {
                for (alpha, beta) in [(1.0, 0.0), (1.0, 1.0), (-0.5, 2.0)] {
                    check(&kernel, dims, op, alpha, beta, &mut rng);
                }
            }
        }
    }
}

#[test]
fn empty_contraction_scales_c() {
    let mut c = vec![2.0f32; 6];
    let dims = Dims { m: 2, n: 3, k: 0 };
    GemmEngine::SEQUENTIAL.gemm(dims, MatRef::n(&[]), MatRef::n(&[]), &mut c, 1.0, 0.5);
    assert_eq!(c, vec![1.0; 6]);
    GemmEngine::SEQUENTIAL.gemm(dims, MatRef::n(&[]), MatRef::n(&[]), &mut c, 1.0, 0.0);
    assert_eq!(c, vec![0.0; 6]);
}

#[test]
#[should_panic(expected = "gemm: B has")]
fn short_operand_panics_instead_of_reading_out_of_bounds() {
    let mut c = vec![0.0f32; 4];
    GemmEngine::SEQUENTIAL.gemm(
        Dims { m: 2, n: 2, k: 2 },
        MatRef::n(&[1.0; 4]),
        MatRef::t(&[1.0; 3]),
        &mut c,
        1.0,
        0.0,
    );
}
