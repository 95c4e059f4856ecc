//! Row-major single-precision GEMM front end: `C (+)= A * B`.
//!
//! Backed by the `gemm` crate (what candle uses) with its AVX-512 kernels enabled
//! (runtime-detected, AVX2/FMA and scalar fallbacks inside the crate); see
//! docs/kernels.md for the measurements behind this choice. Parallel calls split C
//! into one block per worker, each a single-threaded GEMM: on 2 cores that beats
//! the crate's own rayon mode on every conv shape of the network.

use gemm::Parallelism;

/// A read-only strided matrix view: element (i, j) is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub struct Mat<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> Mat<'a> {
    /// A row-major matrix with leading dimension `ld`.
    pub fn rows(data: &'a [f32], ld: usize) -> Self {
        Mat {
            data,
            rs: ld,
            cs: 1,
        }
    }
    /// The transpose of a row-major matrix with leading dimension `ld`.
    pub fn trans(data: &'a [f32], ld: usize) -> Self {
        Mat {
            data,
            rs: 1,
            cs: ld,
        }
    }
    fn check(&self, r: usize, c: usize) {
        if r > 0 && c > 0 {
            let last = (r - 1) * self.rs + (c - 1) * self.cs;
            assert!(last < self.data.len(), "gemm operand out of bounds");
        }
    }
}

/// # Safety
/// All operands must be valid for the given shape and strides, and no one else may
/// write the addressed part of C meanwhile.
// BLAS's operand list (pointer and two strides per matrix): the dispatch passes it
// through unchanged.
#[allow(clippy::too_many_arguments)]
unsafe fn raw(
    m: usize,
    n: usize,
    k: usize,
    a: *const f32,
    a_rs: usize,
    a_cs: usize,
    b: *const f32,
    b_rs: usize,
    b_cs: usize,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if b_cs == 1 && backend() == Backend::Native {
        // SAFETY: AVX-512F checked by `backend`; forwarded contract.
        unsafe { super::avx512_gemm::gemm(m, n, k, a, a_rs, a_cs, b, b_rs, c, ldc, accumulate) };
        return;
    }
    // SAFETY: forwarded contract.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c,
            1,
            ldc as isize,
            accumulate,
            a,
            a_cs as isize,
            a_rs as isize,
            b,
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        )
    }
}

/// Which GEMM runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Our AVX-512 kernel (`kernels::avx512_gemm`), where the CPU has AVX-512F.
    Native,
    /// The `gemm` crate.
    Crate,
}

/// The backend in use: the `gemm` crate (it measured faster, docs/kernels.md)
/// unless `DENSEBODY_GEMM=native` and the CPU has AVX-512F.
pub fn backend() -> Backend {
    use std::sync::OnceLock;
    static B: OnceLock<Backend> = OnceLock::new();
    *B.get_or_init(|| {
        let forced = std::env::var("DENSEBODY_GEMM").ok();
        if forced.as_deref() == Some("native") && super::avx512_gemm::available() {
            Backend::Native
        } else {
            Backend::Crate
        }
    })
}

#[derive(Clone, Copy)]
struct SendPtr<T>(T);
// SAFETY: used only to hand disjoint blocks of C (and shared read-only A, B) to tasks.
unsafe impl<T> Send for SendPtr<T> {}
unsafe impl<T> Sync for SendPtr<T> {}

/// `C[m x n] (row-major, leading dim ldc) = A[m x k] * B[k x n]`, or `+=` when
/// `accumulate`. `parallel` splits the work over the rayon pool (for calls that are
/// not already inside a parallel region).
// BLAS's shape: m, n, k and each operand; called from every conv kernel.
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    m: usize,
    n: usize,
    k: usize,
    a: Mat,
    b: Mat,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
    parallel: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    a.check(m, k);
    b.check(k, n);
    assert!(
        ldc >= n && c.len() >= (m - 1) * ldc + n,
        "gemm output out of bounds"
    );
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                c[i * ldc..i * ldc + n].fill(0.0);
            }
        }
        return;
    }
    let t = super::par::threads();
    let (ap, bp, cp) = (
        SendPtr(a.data.as_ptr()),
        SendPtr(b.data.as_ptr()),
        SendPtr(c.as_mut_ptr()),
    );
    if !parallel || t == 1 || m * n * k < 1 << 18 {
        // SAFETY: bounds checked above; we hold C exclusively.
        unsafe {
            raw(
                m, n, k, ap.0, a.rs, a.cs, bp.0, b.rs, b.cs, cp.0, ldc, accumulate,
            )
        };
        return;
    }
    let split_rows = m >= n || n < 32;
    // Up to 4 blocks per worker, claimed dynamically: on a shared machine one worker
    // is often descheduled for a while, and a static half each left the other idle
    // at the join. But every row block re-packs all of B and every column block all
    // of A, so blocks stay >= 128 rows / 256 columns (32-row blocks made the deep
    // layers at batch 1, 256 x 256 x 2304, 1.5x slower).
    let blocks = if split_rows {
        (4 * t).min(m / 128).max(t.min(m.div_ceil(32)))
    } else {
        (4 * t).min(n / 256).max(t.min(n.div_ceil(64)))
    }
    .max(1);
    let next = std::sync::atomic::AtomicUsize::new(0);
    rayon::scope(|s| {
        for _ in 0..t.min(blocks) {
            let next = &next;
            s.spawn(move |_| {
                let (ap, bp, cp) = (ap, bp, cp);
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if i >= blocks {
                        break;
                    }
                    if split_rows {
                        let (r0, r1) = (m * i / blocks, m * (i + 1) / blocks);
                        if r1 > r0 {
                            // SAFETY: rows r0..r1 of C belong to this block only; A is read.
                            unsafe {
                                raw(
                                    r1 - r0,
                                    n,
                                    k,
                                    ap.0.add(r0 * a.rs),
                                    a.rs,
                                    a.cs,
                                    bp.0,
                                    b.rs,
                                    b.cs,
                                    cp.0.add(r0 * ldc),
                                    ldc,
                                    accumulate,
                                )
                            };
                        }
                    } else {
                        let cb = n.div_ceil(16);
                        let c0 = (cb * i / blocks) * 16;
                        let c1 = ((cb * (i + 1) / blocks) * 16).min(n);
                        if c1 > c0 {
                            // SAFETY: columns c0..c1 of C belong to this block only.
                            unsafe {
                                raw(
                                    m,
                                    c1 - c0,
                                    k,
                                    ap.0,
                                    a.rs,
                                    a.cs,
                                    bp.0.add(c0 * b.cs),
                                    b.rs,
                                    b.cs,
                                    cp.0.add(c0),
                                    ldc,
                                    accumulate,
                                )
                            };
                        }
                    }
                }
            });
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, n: usize, k: usize, a: Mat, b: Mat) -> Vec<f64> {
        let mut c = vec![0f64; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k)
                    .map(|p| {
                        a.data[i * a.rs + p * a.cs] as f64 * b.data[p * b.rs + j * b.cs] as f64
                    })
                    .sum();
            }
        }
        c
    }

    fn vals(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i * 7919 + seed * 104729) % 1009) as f32 / 504.5) - 1.0)
            .collect()
    }

    /// Both backends (where the CPU allows) on odd shapes, both transposes, tails.
    #[test]
    fn backends_match_naive() {
        for &(m, n, k) in &[
            (1, 1, 1),
            (7, 13, 5),
            (6, 64, 128),
            (13, 70, 300),
            (50, 17, 129),
            (3, 3, 144),
        ] {
            let a = vals(m * k, 1);
            let b = vals(k * n, 2);
            for (ta, tb) in [(false, false), (true, false), (false, true)] {
                let am = if ta {
                    Mat::trans(&a, m)
                } else {
                    Mat::rows(&a, k)
                };
                let bm = if tb {
                    Mat::trans(&b, k)
                } else {
                    Mat::rows(&b, n)
                };
                let want = naive(m, n, k, am, bm);
                let scale = want.iter().fold(1e-9f64, |s, v| s.max(v.abs()));
                let mut backends = vec![Backend::Crate];
                if crate::kernels::avx512_gemm::available() {
                    backends.push(Backend::Native);
                }
                for be in backends {
                    for acc in [false, true] {
                        let mut c = vec![0.5f32; m * n];
                        // SAFETY: shapes and strides match the buffers.
                        unsafe {
                            match be {
                                Backend::Native if bm.cs == 1 => super::super::avx512_gemm::gemm(
                                    m,
                                    n,
                                    k,
                                    am.data.as_ptr(),
                                    am.rs,
                                    am.cs,
                                    bm.data.as_ptr(),
                                    bm.rs,
                                    c.as_mut_ptr(),
                                    n,
                                    acc,
                                ),
                                _ => gemm(m, n, k, am, bm, &mut c, n, acc, true),
                            }
                        }
                        let off = if acc { 0.5 } else { 0.0 };
                        let err = c
                            .iter()
                            .zip(&want)
                            .fold(0f64, |e, (x, y)| e.max((*x as f64 - off - y).abs()))
                            / scale;
                        assert!(
                            err < 1e-5,
                            "{be:?} m{m} n{n} k{k} ta{ta} tb{tb} acc{acc}: {err:e}"
                        );
                    }
                }
            }
        }
    }
}
