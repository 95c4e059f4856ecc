//! Per-sample random streams: sample `i` of a dataset depends only on (seed, split, i).
//!
//! Every component (shape, pose, camera, appearance, ...) draws from its own stream
//! so that changing how one component samples does not shift the others.

use crate::config::Split;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: a good 64-bit mixer for deriving independent seeds.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Which component a stream feeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    Shape = 1,
    Pose = 2,
    Camera = 3,
    Appearance = 4,
    Background = 5,
    Occluder = 6,
    Degrade = 7,
}

/// The key of one sample: its seed, split and index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleKey {
    pub seed: u64,
    pub split: Split,
    pub index: u64,
}

impl SampleKey {
    /// The 64-bit seed of one component stream of this sample. The split enters the
    /// hash, so train and test never share a shape or pose seed.
    pub fn stream_seed(&self, stream: Stream) -> u64 {
        let split_tag: u64 = match self.split {
            Split::Train => 0x7472_6169_6E00_0000,
            Split::Test => 0x7465_7374_0000_0000,
        };
        mix64(mix64(mix64(self.seed ^ split_tag) ^ self.index) ^ (stream as u64))
    }

    /// A fresh random generator for one component of this sample.
    pub fn rng(&self, stream: Stream) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.stream_seed(stream))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_by_split_index_and_component() {
        let a = SampleKey {
            seed: 1,
            split: Split::Train,
            index: 0,
        };
        let b = SampleKey {
            split: Split::Test,
            ..a
        };
        let c = SampleKey { index: 1, ..a };
        assert_ne!(a.stream_seed(Stream::Shape), b.stream_seed(Stream::Shape));
        assert_ne!(a.stream_seed(Stream::Shape), c.stream_seed(Stream::Shape));
        assert_ne!(a.stream_seed(Stream::Shape), a.stream_seed(Stream::Pose));
        assert_eq!(a.stream_seed(Stream::Camera), a.stream_seed(Stream::Camera));
    }
}
