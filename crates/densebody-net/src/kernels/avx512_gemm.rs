//! A packing-free AVX-512 GEMM for the conv shapes of this network:
//! `C (+)= A * B` with B row-major (unit column stride: conv weights, output
//! gradients) and A of any strides (im2col tiles or their transpose).
//!
//! Register tile 6 rows x 64 columns (24 zmm accumulators), A broadcast from memory,
//! B rows loaded straight from their row-major storage (a 128 x 64 panel is 32 KiB,
//! L1-resident while it sweeps all rows), K blocked by 128 so the accumulators are
//! flushed to C only once per block. Column tails use masked loads and stores.
//! Selected at run time (`avx512f`); otherwise the `gemm` crate runs (AVX2/FMA or
//! scalar, its own dispatch).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

const MR: usize = 6;
const KC: usize = 128;

/// True when the CPU has AVX-512F (`densebody_body::cpu`, checked once).
pub fn available() -> bool {
    densebody_body::cpu::has_avx512f()
}

/// # Safety
/// AVX-512F must be available; A is m x k with strides (a_rs, a_cs), B is k x n with
/// row stride ldb and unit column stride, C is m x n with row stride ldc, all valid.
#[cfg(target_arch = "x86_64")]
// Raw-pointer micro-kernels with BLAS's operand list; kept flat so they stay
// inlined into the register-blocked loops.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx512f")]
pub unsafe fn gemm(
    m: usize,
    n: usize,
    k: usize,
    a: *const f32,
    a_rs: usize,
    a_cs: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
) {
    let mut k0 = 0;
    while k0 < k {
        let kc = KC.min(k - k0);
        let acc = accumulate || k0 > 0;
        let mut j0 = 0;
        while j0 < n {
            let nc = (n - j0).min(64);
            let nv = nc.div_ceil(16);
            let rem = nc - (nv - 1) * 16;
            let mask: u16 = if rem == 16 { 0xFFFF } else { (1u16 << rem) - 1 };
            let bp = unsafe { b.add(k0 * ldb + j0) };
            let mut i0 = 0;
            while i0 < m {
                let mr = (m - i0).min(MR);
                let ap = unsafe { a.add(i0 * a_rs + k0 * a_cs) };
                let cp = unsafe { c.add(i0 * ldc + j0) };
                // SAFETY: forwarded contract; the tile lies inside A, B and C.
                unsafe {
                    match (mr, nv) {
                        (6, 4) => tile::<6, 4>(kc, ap, a_rs, a_cs, bp, ldb, cp, ldc, acc, mask),
                        (6, 3) => tile::<6, 3>(kc, ap, a_rs, a_cs, bp, ldb, cp, ldc, acc, mask),
                        (6, 2) => tile::<6, 2>(kc, ap, a_rs, a_cs, bp, ldb, cp, ldc, acc, mask),
                        (6, 1) => tile::<6, 1>(kc, ap, a_rs, a_cs, bp, ldb, cp, ldc, acc, mask),
                        (r, 4) => rows::<4>(r, kc, ap, a_rs, a_cs, bp, ldb, cp, ldc, acc, mask),
                        (r, 3) => rows::<3>(r, kc, ap, a_rs, a_cs, bp, ldb, cp, ldc, acc, mask),
                        (r, 2) => rows::<2>(r, kc, ap, a_rs, a_cs, bp, ldb, cp, ldc, acc, mask),
                        (r, _) => rows::<1>(r, kc, ap, a_rs, a_cs, bp, ldb, cp, ldc, acc, mask),
                    }
                }
                i0 += mr;
            }
            j0 += nc;
        }
        k0 += kc;
    }
}

/// Fewer than MR rows: one row at a time.
#[cfg(target_arch = "x86_64")]
// Raw-pointer micro-kernels with BLAS's operand list; kept flat so they stay
// inlined into the register-blocked loops.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx512f")]
unsafe fn rows<const NV: usize>(
    r: usize,
    kc: usize,
    a: *const f32,
    a_rs: usize,
    a_cs: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    acc: bool,
    mask: u16,
) {
    for i in 0..r {
        // SAFETY: row i of the tile.
        unsafe {
            tile::<1, NV>(
                kc,
                a.add(i * a_rs),
                a_rs,
                a_cs,
                b,
                ldb,
                c.add(i * ldc),
                ldc,
                acc,
                mask,
            )
        };
    }
}

#[cfg(target_arch = "x86_64")]
// Raw-pointer micro-kernels with BLAS's operand list; kept flat so they stay
// inlined into the register-blocked loops.
#[allow(clippy::too_many_arguments)]
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn tile<const R: usize, const NV: usize>(
    kc: usize,
    a: *const f32,
    a_rs: usize,
    a_cs: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    acc: bool,
    mask: u16,
) {
    let mut cr = [[_mm512_setzero_ps(); NV]; R];
    for p in 0..kc {
        // SAFETY: p < kc rows of the B panel and A block.
        unsafe {
            let bp = b.add(p * ldb);
            let mut bv = [_mm512_setzero_ps(); NV];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = if v + 1 == NV {
                    _mm512_maskz_loadu_ps(mask, bp.add(16 * v))
                } else {
                    _mm512_loadu_ps(bp.add(16 * v))
                };
            }
            let ap = a.add(p * a_cs);
            for (i, row) in cr.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.add(i * a_rs));
                for v in 0..NV {
                    row[v] = _mm512_fmadd_ps(av, bv[v], row[v]);
                }
            }
        }
    }
    for (i, row) in cr.iter().enumerate() {
        for (v, x) in row.iter().enumerate() {
            // SAFETY: inside C; the last vector is masked to the tile width.
            unsafe {
                let p = c.add(i * ldc + 16 * v);
                let m = if v + 1 == NV { mask } else { 0xFFFF };
                let val = if acc {
                    _mm512_add_ps(*x, _mm512_maskz_loadu_ps(m, p))
                } else {
                    *x
                };
                _mm512_mask_storeu_ps(p, m, val);
            }
        }
    }
}
