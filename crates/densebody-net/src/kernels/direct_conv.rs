//! Inference-only direct convolution on AVX-512, for the encoder's convs.
//!
//! Weights are packed once per layer ([`PackedWeights`]) in panels of 64 output
//! channels, `K = k * k * Cin` rows each. An output tile of 6 pixels x 64 channels
//! (24 zmm accumulators) reads its input straight from the NHWC tensor, one kernel
//! tap at a time (a tap of a pixel is `Cin` contiguous values; padding reads a zero
//! row), so there is neither an im2col matrix nor a per-call repacking of the
//! weights. At batch 1 on small maps (the 4x4..32x32 encoder maps of a 128^2 input)
//! those two copies cost about a third of each layer through im2col + GEMM.
//!
//! Taps are blocked so that one block of a panel (<= 256 KiB) stays in L2 while every
//! tile of a work unit sweeps it; partial sums go through the output between blocks.
//!
//! The deep layers read more weights than fit in cache (a 512 -> 512 layer holds
//! 9.4 MB in f32, layer4 alone 33 MB), once per pass, so they are bound by memory
//! bandwidth. Where every weight of such a layer is exactly an f16 value (the
//! shipped weights are stored in f16) the panels keep them in f16, halving that
//! traffic, and the per-channel BN scale is applied to the sums instead of being
//! folded into the weights: the products are the same as in f32.

use super::conv::{ConvGeom, Epilogue, Workspace};
use super::par::{run_units, threads, SyncPtr};

/// Output channels per packed panel (four 16-lane vectors).
pub const NR: usize = 64;
/// Output pixels per register tile.
const MR: usize = 6;
/// Bytes of one panel's tap block that should stay in L2.
const BLOCK_BYTES: usize = 256 * 1024;
/// How many panel rows ahead a sweep that streams its weights from memory prefetches.
const PREFETCH_ROWS: usize = 128;
/// Layers with more f32 weights than this stream them from memory on every pass;
/// below it they stay cached and f16 conversion would only cost time.
const F16_MIN_BYTES: usize = 2 << 20;

/// Whether the CPU runs this kernel (AVX-512F, checked once).
pub fn available() -> bool {
    super::avx512_gemm::available()
}

/// Whether a layer of this shape runs here: no fused upsampling (the decoder has its
/// own kernel) and enough input and output channels to fill the register tile.
pub fn applies(cin: usize, cout: usize, up: usize) -> bool {
    available() && up == 1 && cin >= 16 && cout >= 32
}

/// Whether a layer's weights (`kd x cout` f32) are too many to stay cached from one
/// pass to the next, so that reading them costs more than computing with them.
pub fn streams_weights(kd: usize, cout: usize) -> bool {
    4 * kd * cout >= F16_MIN_BYTES
}

/// HWIO weights (`K x Cout`) rearranged into panels of [`NR`] output channels: panel
/// `p` holds rows `0..K` of columns `p*NR..(p+1)*NR`, zero past `Cout`.
#[derive(Clone, Debug)]
pub struct PackedWeights {
    k: usize,
    cin: usize,
    cout: usize,
    panels: Panels,
    /// Per-output-channel factor applied to the sums before the bias.
    scale: Option<Vec<f32>>,
}

#[derive(Clone, Debug)]
enum Panels {
    F32(Vec<f32>),
    F16(Vec<half::f16>),
}

impl PackedWeights {
    /// Packs `w` (`k * k * cin` rows of `cout`); `None` when a length disagrees.
    /// With `scale` the layer computes `scale * (w . x)`; otherwise `w . x`.
    pub fn new(
        w: &[f32],
        k: usize,
        cin: usize,
        cout: usize,
        scale: Option<&[f32]>,
    ) -> Option<Self> {
        let kd = k * k * cin;
        if w.len() != kd * cout || kd == 0 || cout == 0 || scale.is_some_and(|s| s.len() != cout) {
            return None;
        }
        let big = streams_weights(kd, cout);
        let exact = |v: &f32| half::f16::from_f32(*v).to_f32() == *v;
        let panels = if big && w.iter().all(exact) {
            Panels::F16(pack(w, kd, cout, half::f16::from_f32))
        } else {
            Panels::F32(pack(w, kd, cout, |v| v))
        };
        Some(PackedWeights {
            k,
            cin,
            cout,
            panels,
            scale: scale.map(<[f32]>::to_vec),
        })
    }

    /// Whether the panels are held in f16.
    pub fn is_f16(&self) -> bool {
        matches!(self.panels, Panels::F16(_))
    }

    fn panels(&self) -> usize {
        self.cout.div_ceil(NR)
    }

    fn kdim(&self) -> usize {
        self.k * self.k * self.cin
    }
}

fn pack<T: Copy + Default>(w: &[f32], kd: usize, cout: usize, conv: impl Fn(f32) -> T) -> Vec<T> {
    let panels = cout.div_ceil(NR);
    let mut data = vec![T::default(); panels * kd * NR];
    for (p, panel) in data.chunks_exact_mut(kd * NR).enumerate() {
        let (c0, c1) = (p * NR, ((p + 1) * NR).min(cout));
        for (row, dst) in panel.chunks_exact_mut(NR).enumerate() {
            for (d, &v) in dst.iter_mut().zip(&w[row * cout + c0..row * cout + c1]) {
                *d = conv(v);
            }
        }
    }
    data
}

/// A work unit: one panel, a run of output tiles.
struct Unit {
    panel: usize,
    tile0: usize,
    tile1: usize,
}

/// `y = epilogue(conv(x, w))` for an NHWC `x` and `y` of geometry `g`.
///
/// # Panics
/// When the CPU lacks AVX-512F, `g.up != 1`, or a length disagrees with `g` (callers
/// check [`applies`] and build `w` for the same layer).
pub fn forward(
    g: &ConvGeom,
    x: &[f32],
    w: &PackedWeights,
    ep: &Epilogue,
    y: &mut [f32],
    ws: &mut Workspace,
) {
    let _t = crate::profile::scope(|| (format!("direct fwd {}", g.label()), 2.0 * g.macs() as f64));
    assert!(
        available() && g.up == 1,
        "direct conv on an unsupported shape"
    );
    assert!(
        w.k == g.k && w.cin == g.cin && w.cout == g.cout,
        "direct conv weights do not match the layer"
    );
    assert_eq!(x.len(), g.n * g.h * g.w * g.cin, "direct conv input");
    assert_eq!(y.len(), g.rows() * g.cout, "direct conv output");
    if let Some(b) = ep.bias {
        assert_eq!(b.len(), g.cout, "direct conv bias");
    }
    if let Some(r) = ep.residual {
        assert_eq!(r.len(), y.len(), "direct conv residual");
    }
    let tiles = g.rows().div_ceil(MR);
    if tiles == 0 {
        return; // an empty batch
    }
    let panels = w.panels();
    // Enough units for every worker (with spares for a descheduled one), each sweeping
    // its panel's tap blocks over as many tiles as that leaves.
    let want = 4 * threads();
    let chunks = want.div_ceil(panels).clamp(1, tiles);
    let per = tiles.div_ceil(chunks);
    let mut units = Vec::new();
    for panel in 0..panels {
        for tile0 in (0..tiles).step_by(per) {
            units.push(Unit {
                panel,
                tile0,
                tile1: (tile0 + per).min(tiles),
            });
        }
    }
    let taps = g.k * g.k;
    let block = (BLOCK_BYTES / (g.cin * NR * 4)).clamp(1, taps);
    let zero = vec![0f32; g.cin];
    let yp = SyncPtr(y.as_mut_ptr());
    let job = Job {
        g,
        scale: w.scale.as_deref().map(|s| s.as_ptr()),
        x: x.as_ptr(),
        zero: zero.as_ptr(),
        bias: ep.bias.map(|b| b.as_ptr()),
        residual: ep.residual.map(|r| r.as_ptr()),
        relu: ep.relu,
    };
    let streams = streams_weights(w.kdim(), w.cout);
    run_units(&mut ws.bufs, &units, |_, u| {
        let len = w.kdim() * NR;
        let panel = match &w.panels {
            Panels::F32(d) => Weights::F32(d[u.panel * len..(u.panel + 1) * len].as_ptr()),
            Panels::F16(d) => Weights::F16(d[u.panel * len..(u.panel + 1) * len].as_ptr()),
        };
        let col0 = u.panel * NR;
        let cols = (g.cout - col0).min(NR);
        for t0 in (0..taps).step_by(block) {
            let t1 = (t0 + block).min(taps);
            for tile in u.tile0..u.tile1 {
                let pix0 = tile * MR;
                let mr = (g.rows() - pix0).min(MR);
                // The first tile of a block pulls it from memory, the others find it
                // in L2.
                let fetch = streams && tile == u.tile0;
                // SAFETY: AVX-512F checked above; pixels pix0..pix0+mr and columns
                // col0..col0+cols of y belong to this unit alone (units split tiles
                // and panels); every read is inside x, the zero row or the panel.
                unsafe { job.tile(pix0, mr, t0, t1, panel, yp, col0, cols, fetch) };
            }
        }
    });
}

/// One panel's weights.
#[derive(Clone, Copy)]
enum Weights {
    F32(*const f32),
    F16(*const half::f16),
}

/// What every tile of one call shares.
struct Job<'a> {
    g: &'a ConvGeom,
    scale: Option<*const f32>,
    x: *const f32,
    zero: *const f32,
    bias: Option<*const f32>,
    residual: Option<*const f32>,
    relu: bool,
}

// SAFETY: the pointers are read-only views of slices that outlive the call.
unsafe impl Sync for Job<'_> {}

impl Job<'_> {
    /// Accumulates taps `t0..t1` of pixels `pix0..pix0+mr` into columns
    /// `col0..col0+cols` of the output: partial sums are stored between tap blocks,
    /// the last block adds them and applies scale, bias, residual and ReLU.
    ///
    /// # Safety
    /// AVX-512F must be available; the ranges must lie inside the call's tensors.
    #[cfg(target_arch = "x86_64")]
    // The AVX-512 tile: its ranges are the hot loop's indices, kept flat.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile(
        &self,
        pix0: usize,
        mr: usize,
        t0: usize,
        t1: usize,
        panel: Weights,
        y: SyncPtr,
        col0: usize,
        cols: usize,
        prefetch: bool,
    ) {
        use std::arch::x86_64::*;
        let g = self.g;
        let (cin, k) = (g.cin, g.k);
        // Pixel coordinates; rows past mr repeat the last pixel (computed, not stored).
        let mut at = [(0usize, 0isize, 0isize); MR];
        for (i, a) in at.iter_mut().enumerate() {
            let p = pix0 + i.min(mr - 1);
            let (b, r) = (p / (g.ho * g.wo), p % (g.ho * g.wo));
            let (oh, ow) = (r / g.wo, r % g.wo);
            *a = (
                b,
                (oh * g.stride) as isize - g.pad as isize,
                (ow * g.stride) as isize - g.pad as isize,
            );
        }
        let mut acc = [[_mm512_setzero_ps(); 4]; MR];
        for t in t0..t1 {
            let (ki, kj) = ((t / k) as isize, (t % k) as isize);
            let mut src = [self.zero; MR];
            for (s, &(b, ih, iw)) in src.iter_mut().zip(&at) {
                let (ih, iw) = (ih + ki, iw + kj);
                if ih >= 0 && iw >= 0 && (ih as usize) < g.h && (iw as usize) < g.w {
                    // SAFETY: an in-bounds pixel of image b.
                    *s = unsafe {
                        self.x
                            .add(((b * g.h + ih as usize) * g.w + iw as usize) * cin)
                    };
                }
            }
            // SAFETY: tap t's rows of the panel; cin values of each source row.
            acc = unsafe {
                match panel {
                    Weights::F32(p) if prefetch => {
                        sweep::<_, true>(acc, &src, p.add(t * cin * NR), cin)
                    }
                    Weights::F32(p) => sweep::<_, false>(acc, &src, p.add(t * cin * NR), cin),
                    Weights::F16(p) if prefetch => {
                        sweep::<_, true>(acc, &src, p.add(t * cin * NR), cin)
                    }
                    Weights::F16(p) => sweep::<_, false>(acc, &src, p.add(t * cin * NR), cin),
                }
            };
        }
        let (first, last) = (t0 == 0, t1 == k * k);
        for (i, row) in acc.iter().enumerate().take(mr) {
            let base = (pix0 + i) * g.cout + col0;
            for (v, a) in row.iter().enumerate() {
                let c = 16 * v;
                if c >= cols {
                    break;
                }
                let m: u16 = if cols - c >= 16 {
                    0xFFFF
                } else {
                    (1u16 << (cols - c)) - 1
                };
                // SAFETY: columns c..c+16 (masked to cols) of output pixel pix0+i.
                unsafe {
                    let out = y.0.add(base + c);
                    let mut val = *a;
                    if !first {
                        val = _mm512_add_ps(val, _mm512_maskz_loadu_ps(m, out));
                    }
                    if last {
                        if let Some(s) = self.scale {
                            val = _mm512_mul_ps(val, _mm512_maskz_loadu_ps(m, s.add(col0 + c)));
                        }
                        if let Some(b) = self.bias {
                            val = _mm512_add_ps(val, _mm512_maskz_loadu_ps(m, b.add(col0 + c)));
                        }
                        if let Some(r) = self.residual {
                            val = _mm512_add_ps(val, _mm512_maskz_loadu_ps(m, r.add(base + c)));
                        }
                        if self.relu {
                            val = _mm512_max_ps(val, _mm512_setzero_ps());
                        }
                    }
                    _mm512_mask_storeu_ps(out, m, val);
                }
            }
        }
    }

    #[cfg(not(target_arch = "x86_64"))]
    // Mirrors the AVX-512 `tile` above.
    #[allow(clippy::too_many_arguments)]
    unsafe fn tile(
        &self,
        _: usize,
        _: usize,
        _: usize,
        _: usize,
        _: Weights,
        _: SyncPtr,
        _: usize,
        _: usize,
        _: bool,
    ) {
        unreachable!("direct conv needs AVX-512F (checked by forward)")
    }
}

/// The inner loop: `acc[i] += src[i][ci] * w[ci]` over `ci < cin`, `w` rows of [`NR`].
/// A separate function taking and returning the accumulators by value, so that they
/// live in registers (inlined into `tile`, they were stored back every step).
///
/// # Safety
/// AVX-512F; every `src[i]` has `cin` values and `w` has `cin` rows of [`NR`].
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn sweep<W: PanelValue, const PREFETCH: bool>(
    mut acc: [[std::arch::x86_64::__m512; 4]; MR],
    src: &[*const f32; MR],
    mut w: *const W,
    cin: usize,
) -> [[std::arch::x86_64::__m512; 4]; MR] {
    use std::arch::x86_64::*;
    let [s0, s1, s2, s3, s4, s5] = *src;
    for ci in 0..cin {
        // SAFETY: per the contract.
        unsafe {
            // Weights stream from memory in the deep layers: ask for them early.
            // (A prefetch past the panel's end is harmless: it never faults.)
            if PREFETCH {
                let ahead = w.wrapping_add(PREFETCH_ROWS * NR) as *const i8;
                let mut line = 0;
                while line < NR * std::mem::size_of::<W>() {
                    _mm_prefetch::<_MM_HINT_T0>(ahead.wrapping_add(line));
                    line += 64;
                }
            }
            let wv = [
                W::load16(w),
                W::load16(w.add(16)),
                W::load16(w.add(32)),
                W::load16(w.add(48)),
            ];
            // One broadcast live at a time: 24 accumulators + 4 weights + 1 <= 32 zmm.
            for (i, s) in [s0, s1, s2, s3, s4, s5].into_iter().enumerate() {
                let a = _mm512_set1_ps(*s.add(ci));
                for v in 0..4 {
                    acc[i][v] = _mm512_fmadd_ps(a, wv[v], acc[i][v]);
                }
            }
            w = w.add(NR);
        }
    }
    acc
}

/// A panel element type: 16 of them load into one f32 vector.
#[cfg(target_arch = "x86_64")]
trait PanelValue {
    /// # Safety
    /// AVX-512F; 16 values readable at `p`.
    unsafe fn load16(p: *const Self) -> std::arch::x86_64::__m512;
}

#[cfg(target_arch = "x86_64")]
impl PanelValue for f32 {
    #[inline(always)]
    unsafe fn load16(p: *const f32) -> std::arch::x86_64::__m512 {
        // SAFETY: per the contract.
        unsafe { std::arch::x86_64::_mm512_loadu_ps(p) }
    }
}

#[cfg(target_arch = "x86_64")]
impl PanelValue for half::f16 {
    #[inline(always)]
    unsafe fn load16(p: *const half::f16) -> std::arch::x86_64::__m512 {
        use std::arch::x86_64::*;
        // SAFETY: per the contract (16 x 2 bytes); vcvtph2ps is AVX-512F.
        unsafe { _mm512_cvtph_ps(_mm256_loadu_si256(p as *const __m256i)) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::conv::conv_forward;
    use crate::kernels::conv::ConvSpec;

    fn vals(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * 7919 + seed * 104729) % 2003) as f32 / 1001.5 - 1.0)
            .collect()
    }

    /// Every shape class against the im2col + GEMM path: strides, padding, 1x1 and
    /// 7x7 kernels, batch > 1, output channels not a multiple of the panel, pixel
    /// counts not a multiple of the tile, and the full epilogue.
    #[test]
    fn matches_im2col_path() {
        if !available() {
            eprintln!("skipped: this CPU has no AVX-512F, the direct conv does not run here");
            return;
        }
        // (n, h, w, cin, cout, k, stride, pad)
        let shapes = [
            (1, 32, 32, 64, 64, 3, 1, 1),
            (1, 16, 16, 64, 128, 3, 2, 1),
            (1, 16, 16, 64, 128, 1, 2, 0),
            (2, 5, 7, 48, 80, 3, 1, 1),
            (1, 4, 4, 512, 96, 3, 1, 1),
            (1, 19, 13, 16, 32, 7, 2, 3),
            (3, 3, 3, 24, 40, 3, 1, 0),
            // Big enough for f16 panels.
            (1, 4, 4, 256, 256, 3, 1, 1),
        ];
        let mut ws = Workspace::new();
        for (si, &(n, h, w, cin, cout, k, s, p)) in shapes.iter().enumerate() {
            let spec = ConvSpec {
                cin,
                cout,
                k,
                stride: s,
                pad: p,
                up: 1,
            };
            let g = ConvGeom::new(n, h, w, spec).unwrap();
            assert!(applies(cin, cout, 1));
            let x = vals(n * h * w * cin, si);
            // f16-exact weights: the big layer must then hold its panels in f16.
            let wt: Vec<f32> = vals(g.kdim() * cout, si + 100)
                .into_iter()
                .map(|v| half::f16::from_f32(v).to_f32())
                .collect();
            let scale: Vec<f32> = vals(cout, si + 400).iter().map(|v| 0.5 + v.abs()).collect();
            let folded: Vec<f32> = wt
                .chunks_exact(cout)
                .flat_map(|r| r.iter().zip(&scale).map(|(w, s)| w * s))
                .collect();
            let bias = vals(cout, si + 200);
            let res = vals(g.rows() * cout, si + 300);
            let plain = PackedWeights::new(&wt, k, cin, cout, None).unwrap();
            let scaled = PackedWeights::new(&wt, k, cin, cout, Some(&scale)).unwrap();
            assert_eq!(scaled.is_f16(), 4 * wt.len() >= F16_MIN_BYTES, "shape {si}");
            for (with_bias, with_res, relu) in [
                (false, false, false),
                (true, true, true),
                (true, false, true),
            ] {
                let ep = Epilogue {
                    bias: with_bias.then_some(bias.as_slice()),
                    residual: with_res.then_some(res.as_slice()),
                    relu,
                };
                for (packed, w_ref) in [(&plain, &wt), (&scaled, &folded)] {
                    let mut want = vec![0f32; g.rows() * cout];
                    conv_forward(&g, &x, w_ref, &ep, &mut want, &mut ws);
                    // NaN-poisoned output: every value must be written.
                    let mut got = vec![f32::NAN; g.rows() * cout];
                    forward(&g, &x, packed, &ep, &mut got, &mut ws);
                    let top = want.iter().fold(1f32, |m, v| m.max(v.abs()));
                    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                        assert!(
                            (a - b).abs() <= 1e-5 * top,
                            "shape {si} value {i}: direct {a} vs im2col {b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn empty_batch_writes_nothing() {
        if !available() {
            eprintln!("skipped: this CPU has no AVX-512F, the direct conv does not run here");
            return;
        }
        let spec = ConvSpec {
            cin: 16,
            cout: 32,
            k: 3,
            stride: 1,
            pad: 1,
            up: 1,
        };
        let g = ConvGeom::new(0, 4, 4, spec).unwrap();
        let p = PackedWeights::new(&vals(9 * 16 * 32, 0), 3, 16, 32, None).unwrap();
        let mut y = Vec::new();
        forward(
            &g,
            &[],
            &p,
            &Epilogue::default(),
            &mut y,
            &mut Workspace::new(),
        );
        assert!(y.is_empty());
    }

    #[test]
    fn packing_rejects_inconsistent_weights() {
        assert!(PackedWeights::new(&[0.0; 10], 3, 1, 1, None).is_none());
        assert!(PackedWeights::new(&[], 3, 0, 4, None).is_none());
        assert!(PackedWeights::new(&[0.0; 9], 3, 1, 1, Some(&[1.0, 2.0])).is_none());
        let p = PackedWeights::new(&vals(9 * 2 * 70, 1), 3, 2, 70, None).unwrap();
        assert_eq!(p.panels(), 2);
        let Panels::F32(d) = &p.panels else {
            panic!("a small layer is packed in f32")
        };
        assert_eq!(d.len(), 2 * 18 * NR);
        // Columns past Cout are zero in the last panel.
        assert!(d[18 * NR..]
            .chunks_exact(NR)
            .all(|r| r[6..].iter().all(|&v| v == 0.0)));
        // Large but not f16-exact: f32.
        let w: Vec<f32> = (0..9 * 256 * 256).map(|i| 1.0 + i as f32 * 1e-7).collect();
        assert!(!PackedWeights::new(&w, 3, 256, 256, None).unwrap().is_f16());
    }
}
