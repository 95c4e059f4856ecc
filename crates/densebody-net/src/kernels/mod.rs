//! Fast CPU kernels over NHWC f32 data: convolution (im2col + GEMM), batch norm,
//! pooling, upsampling and element-wise helpers. The layers in `crate::layers` are
//! thin stateful wrappers over these.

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
