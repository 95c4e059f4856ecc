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
    /// Process CPU time (user + system) spent, if the OS reports it (Linux).
    pub cpu_seconds: Option<f64>,
    /// Samples per CPU-second: the per-core rate, unaffected by other load on a
    /// shared machine (wall-clock rates are).
    pub samples_per_cpu_s: Option<f64>,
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
    let cpu0 = process_cpu_seconds();
    let mut bytes = 0;
    for s in SampleStream::new(synth, seed, split, 0, Some(count), workers) {
        let s = s?;
        bytes = s.image.len() + s.map.len() * 4;
    }
    let seconds = start.elapsed().as_secs_f64().max(1e-9);
    let cpu = match (cpu0, process_cpu_seconds()) {
        (Some(a), Some(b)) if b > a => Some(b - a),
        _ => None,
    };
    let rate = count as f64 / seconds;
    Ok(BenchReport {
        samples: count,
        workers,
        resolution: res,
        map_resolution: mres,
        seconds,
        samples_per_s: rate,
        samples_per_s_per_core: rate / workers as f64,
        cpu_seconds: cpu,
        samples_per_cpu_s: cpu.map(|c| count as f64 / c),
        bytes_per_sample: bytes,
    })
}

/// User + system CPU time of this process from /proc/self/stat (Linux; USER_HZ = 100).
pub fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14, 15.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn cpu_time_advances() {
        let Some(a) = super::process_cpu_seconds() else {
            return;
        };
        let mut x = 0u64;
        let t = std::time::Instant::now();
        while t.elapsed().as_millis() < 60 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        let b = super::process_cpu_seconds().unwrap();
        assert!(b >= a);
    }
}
