//! Parallel helpers: a fixed set of worker tasks pulling work units from a shared
//! counter, each with its own reusable scratch (no per-unit allocation).

use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Worker count: rayon's pool size (2 on the reference machine).
pub fn threads() -> usize {
    rayon::current_num_threads().max(1)
}

/// Runs `f(scratch, unit)` for every unit in `units`, one task per scratch entry.
/// Units are claimed dynamically so uneven units balance out.
pub fn run_units<S: Send, U: Sync>(scratch: &mut [S], units: &[U], f: impl Fn(&mut S, &U) + Sync) {
    if scratch.is_empty() {
        return;
    }
    if scratch.len() == 1 || units.len() <= 1 {
        for u in units {
            f(&mut scratch[0], u);
        }
        return;
    }
    let next = AtomicUsize::new(0);
    rayon::scope(|s| {
        for sc in scratch.iter_mut() {
            let next = &next;
            let f = &f;
            s.spawn(move |_| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= units.len() {
                    break;
                }
                f(sc, &units[i]);
            });
        }
    });
}

/// A raw pointer that may cross threads. Users guarantee that concurrent writers
/// touch disjoint index ranges.
#[derive(Clone, Copy)]
pub struct SyncPtr(pub *mut f32);
// SAFETY: only used for disjoint writes, as documented on each use.
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}

impl SyncPtr {
    /// # Safety
    /// `off..off+len` must be in bounds and not written by anyone else meanwhile.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn slice(&self, off: usize, len: usize) -> &mut [f32] {
        unsafe { std::slice::from_raw_parts_mut(self.0.add(off), len) }
    }
}

/// Element-wise work is split in chunks of this many values.
pub const CHUNK: usize = 1 << 15;

/// `y[i] = f(x[i])` in parallel.
pub fn map(x: &[f32], y: &mut [f32], f: impl Fn(f32) -> f32 + Sync) {
    y.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(yc, xc)| yc.iter_mut().zip(xc).for_each(|(o, &v)| *o = f(v)));
}

/// `y[i] = f(y[i], x[i])` in parallel.
pub fn zip_inplace(y: &mut [f32], x: &[f32], f: impl Fn(f32, f32) -> f32 + Sync) {
    y.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(yc, xc)| yc.iter_mut().zip(xc).for_each(|(o, &v)| *o = f(*o, v)));
}

/// Fills with zeros in parallel (fresh pages fault in on both cores).
pub fn zero(y: &mut [f32]) {
    y.par_chunks_mut(CHUNK).for_each(|c| c.fill(0.0));
}

/// `y[i] = f(y[i])` in parallel.
pub fn map_inplace(y: &mut [f32], f: impl Fn(f32) -> f32 + Sync) {
    y.par_chunks_mut(CHUNK)
        .for_each(|c| c.iter_mut().for_each(|v| *v = f(*v)));
}
