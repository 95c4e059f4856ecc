//! SURREAL-like synthetic samples for training and testing the DenseBody network.
//!
//! A sample is a photo-like RGB image of a shaped, posed body (software-rendered
//! with clothing, hair, lights, background, occluders and camera degradations) and
//! its ground truth: the UV position map in the crop frame (densebody_uvmap), the
//! 24 SMPL-named joints in 3D (camera frame) and 2D (pixels), beta, theta and the
//! camera. Sample `i` depends only on (seed, split, i). docs/dataset.md describes
//! the on-disk format and the split.

#![forbid(unsafe_code)]

pub mod appearance;
pub mod background;
pub mod bench;
pub mod camera;
pub mod clips;
pub mod config;
pub mod degrade;
pub mod error;
pub mod fastpose;
pub mod group;
pub mod material;
pub mod pose;
pub mod preview;
pub mod raster;
pub mod rng;
pub mod roles;
pub mod sample;
pub mod shade;
pub mod shard;
pub mod stream;
#[cfg(any(test, feature = "test-support"))]
pub mod testmodel;
mod vec3;

pub use bench::{bench_synth, BenchReport};
pub use camera::{Camera, Crop};
pub use config::{Split, SynthConfig};
pub use error::SynthError;
pub use group::{GroupConfig, GroupMeta, GroupPerson, GroupSample, PeopleRange};
pub use pose::{MotionClip, PoseSources, ProceduralPoses};
pub use sample::{sample_crop_frame, Sample, SampleMeta, Synthesizer, Workspace};
pub use shard::{DatasetIndex, ShardReader, ShardWriter};
pub use stream::SampleStream;
