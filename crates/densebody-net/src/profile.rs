//! Opt-in per-layer timing for `densebody bench net --profile`.
//!
//! Off by default: a disabled [`scope`] costs one relaxed atomic load and builds no
//! name. When enabled, every timed kernel call appends a [`Record`]; [`take`]
//! returns and clears them. Calls on the network are serialised, so the records of
//! one forward / training step come out in execution order.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Instant;

static ENABLED: AtomicBool = AtomicBool::new(false);
static RECORDS: Mutex<Vec<Record>> = Mutex::new(Vec::new());

/// One timed call.
#[derive(Clone, Debug)]
pub struct Record {
    /// What ran, with its shape (e.g. `conv fwd 3x3 64->64 s1 up1 64x64 n1`).
    pub name: String,
    pub secs: f64,
    /// Floating-point operations of the call (2 per multiply-add), 0 when not a conv.
    pub flops: f64,
}

/// Turns recording on or off (process-wide).
pub fn enable(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

/// Whether recording is on.
pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// Returns the records so far and clears them.
pub fn take() -> Vec<Record> {
    std::mem::take(&mut *RECORDS.lock().unwrap_or_else(|e| e.into_inner()))
}

/// A running timer; records on drop.
pub struct Scope {
    name: String,
    flops: f64,
    t0: Instant,
}

impl Drop for Scope {
    fn drop(&mut self) {
        let secs = self.t0.elapsed().as_secs_f64();
        RECORDS
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(Record {
                name: std::mem::take(&mut self.name),
                secs,
                flops: self.flops,
            });
    }
}

/// Starts a timer named by `name()` when recording is on (`None` otherwise).
pub fn scope(name: impl FnOnce() -> (String, f64)) -> Option<Scope> {
    if !enabled() {
        return None;
    }
    let (name, flops) = name();
    Some(Scope {
        name,
        flops,
        t0: Instant::now(),
    })
}
