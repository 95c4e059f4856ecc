//! Fast CPU kernels over NHWC f32 data: convolution (im2col + GEMM), batch norm,
//! pooling, upsampling and element-wise helpers. The layers in `crate::layers` are
//! thin stateful wrappers over these.

/// The dimensions of an NHWC tensor: batch, height, width, channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Nhwc {
    pub n: usize,
    pub h: usize,
    pub w: usize,
    pub c: usize,
}

pub mod avx512_gemm;
pub mod bn;
pub mod conv;
pub mod direct_conv;
pub mod few_channel_conv;
pub mod gemm;
pub mod par;
pub mod pool;
pub mod upconv;
pub mod upsample;
