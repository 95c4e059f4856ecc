//! On-the-fly sample stream for training: worker threads generate samples into a
//! bounded channel; the iterator yields them in index order, so the stream is the
//! same for any number of workers. Memory is bounded by `window` samples.

use crate::config::Split;
use crate::error::SynthError;
use crate::rng::SampleKey;
use crate::sample::{Sample, Synthesizer, Workspace};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Ordered, bounded, multi-threaded stream of samples `start, start+1, ...`.
pub struct SampleStream {
    rx: Option<Receiver<(u64, Result<Sample, SynthError>)>>,
    pending: BTreeMap<u64, Result<Sample, SynthError>>,
    next: u64,
    end: Option<u64>,
    consumed: Arc<AtomicU64>,
    claim: Arc<AtomicU64>,
    window: u64,
    stop: Arc<AtomicBool>,
    workers: Vec<JoinHandle<()>>,
}

impl SampleStream {
    /// Streams samples `start..start+count` (forever with `count = None`) of
    /// (seed, split) on `workers` threads (0 = available parallelism).
    pub fn new(
        synth: Arc<Synthesizer>,
        seed: u64,
        split: Split,
        start: u64,
        count: Option<u64>,
        workers: usize,
    ) -> Self {
        let workers = if workers == 0 {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        } else {
            workers
        };
        // At most `window` samples are in flight or waiting to be reordered.
        let window = (2 * workers + 2) as u64;
        let end = count.map(|c| start.saturating_add(c));
        let (tx, rx) = sync_channel(window as usize);
        let claim = Arc::new(AtomicU64::new(start));
        let consumed = Arc::new(AtomicU64::new(start));
        let stop = Arc::new(AtomicBool::new(false));
        let handles = (0..workers)
            .map(|_| {
                let (synth, tx, claim, consumed, stop) = (
                    synth.clone(),
                    tx.clone(),
                    claim.clone(),
                    consumed.clone(),
                    stop.clone(),
                );
                std::thread::spawn(move || {
                    let mut ws = Workspace::default();
                    loop {
                        if stop.load(Ordering::Relaxed) {
                            return;
                        }
                        let i = claim.fetch_add(1, Ordering::Relaxed);
                        if end.is_some_and(|e| i >= e) {
                            return;
                        }
                        while i >= consumed.load(Ordering::Acquire) + window {
                            if stop.load(Ordering::Relaxed) {
                                return;
                            }
                            std::thread::sleep(std::time::Duration::from_micros(200));
                        }
                        let s = synth.generate_with(
                            SampleKey {
                                seed,
                                split,
                                index: i,
                            },
                            &mut ws,
                        );
                        if tx.send((i, s)).is_err() {
                            return;
                        }
                    }
                })
            })
            .collect();
        SampleStream {
            rx: Some(rx),
            pending: BTreeMap::new(),
            next: start,
            end,
            consumed,
            claim,
            window,
            stop,
            workers: handles,
        }
    }
}

impl SampleStream {
    /// Most samples generated ahead of the consumer (in flight, queued or waiting
    /// to be reordered): memory is bounded by this many samples.
    pub fn window(&self) -> u64 {
        self.window
    }

    /// Highest sample index a worker has started, plus one (diagnostics).
    pub fn started(&self) -> u64 {
        self.claim.load(Ordering::Relaxed)
    }
}

impl Iterator for SampleStream {
    type Item = Result<Sample, SynthError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.end.is_some_and(|e| self.next >= e) {
            return None;
        }
        loop {
            if let Some(s) = self.pending.remove(&self.next) {
                self.next += 1;
                self.consumed.store(self.next, Ordering::Release);
                return Some(s);
            }
            match self.rx.as_ref()?.recv() {
                Ok((i, s)) => {
                    self.pending.insert(i, s);
                }
                Err(_) => return None,
            }
        }
    }
}

impl Drop for SampleStream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Dropping the receiver unblocks workers waiting on a full channel.
        self.rx.take();
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SynthConfig;
    use crate::pose::PoseSources;

    #[test]
    fn a_slow_consumer_keeps_the_workers_within_the_window() {
        let model = Arc::new(crate::testmodel::tube_man());
        let poses = PoseSources::procedural_only(&model).unwrap();
        let cfg = SynthConfig {
            resolution: 32,
            map_resolution: 16,
            ..SynthConfig::default()
        };
        let synth = Arc::new(Synthesizer::new(model, cfg, poses).unwrap());
        let mut s = SampleStream::new(synth, 1, Split::Train, 0, None, 3);
        for i in 0..6 {
            assert_eq!(s.next().unwrap().unwrap().meta.index, i);
            std::thread::sleep(std::time::Duration::from_millis(30));
            // Workers may each hold one claimed index beyond the window.
            assert!(
                s.started() <= i + 1 + s.window() + 3,
                "started {} after consuming {}",
                s.started(),
                i + 1
            );
        }
    }
}
