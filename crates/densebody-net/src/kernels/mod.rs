//! Fast CPU kernels over NHWC f32 data: convolution (im2col + GEMM), batch norm,
//! pooling, upsampling and element-wise helpers. The layers in `crate::layers` are
//! thin stateful wrappers over these.

pub mod bn;
pub mod conv;
pub mod gemm;
pub mod par;
pub mod pool;
pub mod tiny;
pub mod ukernel;
pub mod upconv;
pub mod upsample;
