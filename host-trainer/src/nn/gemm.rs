//! The one matrix-product interface every layer uses, and its implementation on the `gemm` crate.

/// Whether an operand enters the product as stored or transposed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// Use the stored matrix.
    N,
    /// Use the transpose of the stored matrix.
    T,
}

/// A row-major contiguous f32 matrix operand together with how it enters the product.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a> {
    /// The stored elements, row-major without padding.
    pub data: &'a [f32],
    /// Whether the stored matrix is transposed before the product.
    pub op: Op,
}

impl<'a> MatRef<'a> {
    /// An operand used as stored.
    pub fn n(data: &'a [f32]) -> Self {
        Self { data, op: Op::N }
    }

    /// An operand used transposed.
    pub fn t(data: &'a [f32]) -> Self {
        Self { data, op: Op::T }
    }
}

/// Sizes of a product `C (m x n) = op(A) (m x k) · op(B) (k x n)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Rows of `C` and of `op(A)`.
    pub m: usize,
    /// Columns of `C` and of `op(B)`.
    pub n: usize,
    /// The contracted dimension.
    pub k: usize,
}

/// `C = alpha · op(A) · op(B) + beta · C` on row-major contiguous f32 buffers.
///
/// `A` is stored `m x k` for [`Op::N`] and `k x m` for [`Op::T`]; `B` is stored `k x n` or `n x k`;
/// `C` is `m x n`. With `beta == 0` the old contents of `C` are not read (NaN in `C` is harmless).
/// Implementations must panic if a slice is shorter than its shape requires.
pub trait Gemm: Sync {
    /// Computes `C = alpha · op(A) · op(B) + beta · C`.
    fn gemm(&self, dims: Dims, a: MatRef<'_>, b: MatRef<'_>, c: &mut [f32], alpha: f32, beta: f32);
}

/// How many threads one product may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Parallelism {
    /// The calling thread only; use this inside `rayon::join` branches.
    Sequential,
    /// Split each product over this many threads of the global Rayon pool.
    Rayon(usize),
}

/// [`Gemm`] backed by the `gemm` crate, which picks AVX2/FMA kernels at run time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GemmEngine {
    /// Threads used per product.
    pub parallelism: Parallelism,
}

impl GemmEngine {
    /// A kernel that runs every product on the calling thread.
    pub const SEQUENTIAL: Self = Self {
        parallelism: Parallelism::Sequential,
    };

    /// A kernel that splits every product over `threads` Rayon threads.
    pub fn rayon(threads: usize) -> Self {
        Self {
            parallelism: Parallelism::Rayon(threads),
        }
    }
}

impl Gemm for GemmEngine {
    fn gemm(&self, dims: Dims, a: MatRef<'_>, b: MatRef<'_>, c: &mut [f32], alpha: f32, beta: f32) {
        let Dims { m, n, k } = dims;
        assert!(
            a.data.len() >= m * k,
            "gemm: A has {} elements, needs {}",
            a.data.len(),
            m * k
        );
        assert!(
            b.data.len() >= k * n,
            "gemm: B has {} elements, needs {}",
            b.data.len(),
            k * n
        );
        assert!(
            c.len() >= m * n,
            "gemm: C has {} elements, needs {}",
            c.len(),
            m * n
        );
        if m == 0 || n == 0 {
            return;
        }
        if k == 0 {
            // An empty sum: the crate might leave C untouched, BLAS semantics say C = beta·C.
            let c = &mut c[..m * n];
            if beta == 0.0 {
                c.fill(0.0);
            } else {
                c.iter_mut().for_each(|x| *x *= beta);
            }
            return;
        }
        let (mi, ni, ki) = (m as isize, n as isize, k as isize);
        // (column stride, row stride) of op(A) and op(B) as seen through the stored row-major data.
        let (a_cs, a_rs) = match a.op {
            Op::N => (1, ki),
            Op::T => (mi, 1),
        };
        let (b_cs, b_rs) = match b.op {
            Op::N => (1, ni),
            Op::T => (ki, 1),
        };
        let parallelism = match self.parallelism {
            Parallelism::Sequential => gemm::Parallelism::None,
            Parallelism::Rayon(t) => gemm::Parallelism::Rayon(t.max(1)),
        };
        // SAFETY: the asserts above guarantee every element addressed by these strides and sizes
        // lies inside the slices; `c` is borrowed mutably, so it cannot alias `a` or `b`.
        // The crate names the scale factors the other way round: dst = alpha·dst + beta·lhs·rhs.
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                c.as_mut_ptr(),
                1,
                ni,
                beta != 0.0,
                a.data.as_ptr(),
                a_cs,
                a_rs,
                b.data.as_ptr(),
                b_cs,
                b_rs,
                beta,
                alpha,
                false,
                false,
                false,
                parallelism,
            );
        }
    }
}
