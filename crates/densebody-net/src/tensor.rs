//! A minimal NHWC f32 tensor: the activation type of the fast CPU path.
//!
//! Channels are innermost so a convolution's im2col rows are contiguous channel runs
//! and the GEMM output is directly the next layer's input.

use crate::NetError;

/// A dense 4-D f32 tensor laid out N, H, W, C (row-major, C fastest).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tensor {
    pub n: usize,
    pub h: usize,
    pub w: usize,
    pub c: usize,
    pub data: Vec<f32>,
}

impl Tensor {
    /// The dimensions, for the kernels.
    pub fn dims(&self) -> crate::kernels::Nhwc {
        crate::kernels::Nhwc {
            n: self.n,
            h: self.h,
            w: self.w,
            c: self.c,
        }
    }

    /// A zero-filled tensor.
    pub fn zeros(n: usize, h: usize, w: usize, c: usize) -> Self {
        Tensor {
            n,
            h,
            w,
            c,
            data: vec![0.0; n * h * w * c],
        }
    }

    /// Wraps `data` (NHWC order); fails when its length does not match the shape.
    pub fn from_vec(
        n: usize,
        h: usize,
        w: usize,
        c: usize,
        data: Vec<f32>,
    ) -> Result<Self, NetError> {
        if data.len() != n * h * w * c {
            return Err(NetError::Shape(format!(
                "tensor data has {} values, shape {n}x{h}x{w}x{c} needs {}",
                data.len(),
                n * h * w * c
            )));
        }
        Ok(Tensor { n, h, w, c, data })
    }

    /// Builds an NHWC tensor from NCHW data (the PyTorch / candle layout).
    pub fn from_nchw(
        n: usize,
        c: usize,
        h: usize,
        w: usize,
        src: &[f32],
    ) -> Result<Self, NetError> {
        if src.len() != n * c * h * w {
            return Err(NetError::Shape(format!(
                "NCHW data has {} values, shape {n}x{c}x{h}x{w} needs {}",
                src.len(),
                n * c * h * w
            )));
        }
        let mut t = Tensor::zeros(n, h, w, c);
        for b in 0..n {
            for ch in 0..c {
                for y in 0..h {
                    for x in 0..w {
                        t.data[((b * h + y) * w + x) * c + ch] =
                            src[((b * c + ch) * h + y) * w + x];
                    }
                }
            }
        }
        Ok(t)
    }

    /// The data in NCHW order.
    pub fn to_nchw(&self) -> Vec<f32> {
        let (n, h, w, c) = self.shape();
        let mut out = vec![0.0; self.data.len()];
        for b in 0..n {
            for y in 0..h {
                for x in 0..w {
                    for ch in 0..c {
                        out[((b * c + ch) * h + y) * w + x] =
                            self.data[((b * h + y) * w + x) * c + ch];
                    }
                }
            }
        }
        out
    }

    /// (n, h, w, c).
    pub fn shape(&self) -> (usize, usize, usize, usize) {
        (self.n, self.h, self.w, self.c)
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when the tensor holds no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Reshapes in place, reusing the allocation. New elements (if it grows) are zero,
    /// existing ones keep stale values: callers overwrite the whole buffer.
    pub fn resize(&mut self, n: usize, h: usize, w: usize, c: usize) {
        self.n = n;
        self.h = h;
        self.w = w;
        self.c = c;
        let len = n * h * w * c;
        if self.data.len() != len {
            self.data.resize(len, 0.0);
        }
    }

    /// Elements of image `b` (h * w * c values).
    pub fn image(&self, b: usize) -> &[f32] {
        let s = self.h * self.w * self.c;
        &self.data[b * s..(b + 1) * s]
    }
}
