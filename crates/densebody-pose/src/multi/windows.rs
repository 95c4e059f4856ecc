//! The windows the search runs the detector on besides the whole photo.

/// A rectangle of the photo, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

/// Windows at most this much wider than tall (more columns on wide photos).
pub const MAX_WINDOW_ASPECT: f64 = 1.25;
/// Windows at most this much taller than wide (overlapping rows on tall photos).
pub const MAX_WINDOW_TALL: f64 = 2.5;

/// `n` starts of segments of `len` spread evenly over `total`, the first at 0,
/// the last ending at `total`.
fn spread(total: u32, len: u32, n: u32) -> Vec<u32> {
    if n <= 1 || len >= total {
        return vec![0];
    }
    let room = f64::from(total - len);
    (0..n)
        .map(|i| (room * f64::from(i) / f64::from(n - 1)).round() as u32)
        .collect()
}

/// One level of windows: `cols` columns, each 3/(2·cols + 1) of the photo's
/// width so that neighbours overlap by a third of a column; full height, or
/// overlapping rows (by a third) when that would make them taller than
/// [`MAX_WINDOW_TALL`] times their width.
fn level(width: u32, height: u32, cols: u32) -> Vec<Window> {
    let ww = (f64::from(width) * 3.0 / f64::from(2 * cols + 1))
        .round()
        .clamp(1.0, f64::from(width)) as u32;
    let wh = (f64::from(ww) * MAX_WINDOW_TALL)
        .round()
        .clamp(1.0, f64::from(height)) as u32;
    let rows = if wh >= height {
        1
    } else {
        1 + (f64::from(height - wh) / (f64::from(wh) * 2.0 / 3.0)).ceil() as u32
    };
    let mut out = Vec::new();
    for &y in &spread(height, wh, rows) {
        for &x in &spread(width, ww, cols) {
            out.push(Window {
                x,
                y,
                width: ww,
                height: wh,
            });
        }
    }
    out
}

/// The windows searched besides the whole photo, coarse to fine: a level of `c`
/// columns, then one of `c + 1`, where `c` is 2, or more on photos wider than
/// [`MAX_WINDOW_ASPECT`] times their height (so that windows stay about square
/// or taller). A level that would take the total over `max_windows` is left out,
/// with every finer one; windows repeating an earlier one are dropped.
pub fn windows(width: u32, height: u32, max_windows: usize) -> Vec<Window> {
    let mut out: Vec<Window> = Vec::new();
    for w in levels(width, height, max_windows).into_iter().flatten() {
        if !out.contains(&w) {
            out.push(w);
        }
    }
    out
}

/// [`windows`] level by level, repeats included.
pub(super) fn levels(width: u32, height: u32, max_windows: usize) -> Vec<Vec<Window>> {
    if width < 2 || height < 2 {
        return Vec::new();
    }
    // Columns of width 3W/(2c+1) <= MAX_WINDOW_ASPECT * H.
    let aspect = f64::from(width) / f64::from(height);
    let cols = ((3.0 * aspect / MAX_WINDOW_ASPECT - 1.0) / 2.0).ceil();
    let first = cols.clamp(2.0, 64.0) as u32;
    let mut out = Vec::new();
    let mut total = 0;
    for cols in [first, first + 1] {
        let l = level(width, height, cols);
        total += l.len();
        if total > max_windows {
            break;
        }
        out.push(l);
    }
    out
}
