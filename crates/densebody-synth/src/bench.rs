//! Throughput measurement of whole samples (pose + render + degradations + GT map).

use crate::config::Split;
use crate::error::SynthError;
use crate::sample::Synthesizer;
use crate::stream::SampleStream;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Result of [`bench_synth`].
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub samples: u64,
    pub workers: usize,
    pub resolution: usize,
    pub map_resolution: usize,
    pub seconds: f64,
    pub samples_per_s: f64,
    /// Throughput divided by the number of worker threads.
    pub samples_per_s_per_core: f64,
    /// Peak number of bytes held by yielded samples at once (always one sample here:
    /// the stream is consumed as it goes).
    pub bytes_per_sample: usize,
}

/// Generates `count` samples on `workers` threads (in memory, nothing written)
/// and reports the rate.
pub fn bench_synth(
    synth: Arc<Synthesizer>,
    seed: u64,
    split: Split,
    count: u64,
    workers: usize,
) -> Result<BenchReport, SynthError> {
    let workers = workers.max(1);
    let (res, mres) = (synth.config().resolution, synth.config().map_resolution);
    // Warm-up sample (page faults, lazy statics) outside the timing.
    synth.generate(seed, split, u64::MAX)?;
    let start = Instant::now();
    let mut bytes = 0;
    for s in SampleStream::new(synth, seed, split, 0, Some(count), workers) {
        let s = s?;
        bytes = s.image.len() + s.map.len() * 4;
    }
    let seconds = start.elapsed().as_secs_f64().max(1e-9);
    let rate = count as f64 / seconds;
    Ok(BenchReport {
        samples: count,
        workers,
        resolution: res,
        map_resolution: mres,
        seconds,
        samples_per_s: rate,
        samples_per_s_per_core: rate / workers as f64,
        bytes_per_sample: bytes,
    })
}
