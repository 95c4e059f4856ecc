//! When two candidates are one region, and two found people one person.

use crate::landmarks::unproject;
use crate::roi::Roi;
use crate::{Detection, Person, NUM_LANDMARKS};

/// Two crops are one region when their centres are closer than this fraction
/// of the larger side ...
pub const SAME_REGION_DISTANCE: f32 = 0.15;
/// ... and their sides differ by less than this factor.
pub const SAME_REGION_SCALE: f32 = 1.75;

/// Whether two detector crops cover the same region (and so, the same person).
pub fn same_region(a: &Roi, b: &Roi) -> bool {
    let (big, small) = (a.size.max(b.size), a.size.min(b.size));
    if !(small > 0.0 && big.is_finite()) {
        return false;
    }
    let d = (a.cx - b.cx).hypot(a.cy - b.cy);
    d < SAME_REGION_DISTANCE * big && big < SAME_REGION_SCALE * small
}

/// Groups detections of the same region, strongest first: each group is led by
/// its strongest detection; the others joined it because [`same_region`] holds
/// with the leader. Items are (window index, detection); groups come back as
/// indices into `dets`, by descending leader score.
pub fn group_regions(dets: &[(usize, Detection)]) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..dets.len()).collect();
    order.sort_by(|&a, &b| dets[b].1.score.total_cmp(&dets[a].1.score));
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for i in order {
        let roi = &dets[i].1.roi;
        match groups
            .iter_mut()
            .find(|g| same_region(&dets[g[0]].1.roi, roi))
        {
            Some(g) => g.push(i),
            None => groups.push(vec![i]),
        }
    }
    groups
}

/// A body's landmarks spread over at least this fraction of its crop's height.
pub const MIN_CROP_EXTENT: f32 = 0.3;

/// Whether a person's landmarks look like a body in its crop (the crop is
/// turned upright by the detector): the nose above the shoulders' midpoint,
/// that above the hips' midpoint, and all 33 points spread over at least
/// [`MIN_CROP_EXTENT`] of the crop's height. Texture false positives tend to
/// fold the skeleton into a small or jumbled patch.
pub fn plausible(p: &Person) -> bool {
    if p.landmarks.len() < NUM_LANDMARKS {
        return false;
    }
    let roi = &p.detection.roi;
    let crop: Vec<[f32; 2]> = p
        .landmarks
        .iter()
        .map(|l| unproject(l.x, l.y, roi))
        .collect();
    if crop.iter().flatten().any(|v| !v.is_finite()) {
        return false;
    }
    let y = |i: usize| crop[i][1];
    let shoulders = 0.5 * (y(11) + y(12));
    let hips = 0.5 * (y(23) + y(24));
    let (lo, hi) = crop.iter().fold((f32::MAX, f32::MIN), |(lo, hi), c| {
        (lo.min(c[1]), hi.max(c[1]))
    });
    y(0) < shoulders && shoulders < hips && hi - lo >= MIN_CROP_EXTENT
}

/// Masks of one person: the smaller one must lie at least this much inside the
/// other ...
pub const SAME_MASK_OVERLAP: f32 = 0.5;
/// ... or their shoulders and hips be closer than this fraction of the larger
/// torso (mean distance).
pub const SAME_TORSO_DISTANCE: f32 = 0.3;
/// Mask comparison grid: about this many samples along the larger crop.
const MASK_GRID: f32 = 64.0;

/// Axis-aligned bounds (x0, y0, x1, y1) of a rotated square crop.
fn roi_bounds(r: &Roi) -> [f32; 4] {
    let half = 0.5 * r.size * (r.rotation.cos().abs() + r.rotation.sin().abs());
    [r.cx - half, r.cy - half, r.cx + half, r.cy + half]
}

/// How much of the smaller segmentation mask (> 0.5) lies inside the other,
/// counted on the photo (`width` x `height`) on a coarse grid; 0 when either is
/// empty.
pub fn mask_overlap(a: &Person, b: &Person, width: u32, height: u32) -> f32 {
    let clip = |r: [f32; 4]| {
        [
            r[0].max(0.0),
            r[1].max(0.0),
            r[2].min(width as f32),
            r[3].min(height as f32),
        ]
    };
    let (ba, bb) = (
        clip(roi_bounds(&a.detection.roi)),
        clip(roi_bounds(&b.detection.roi)),
    );
    let side = |r: &[f32; 4]| (r[2] - r[0]).max(r[3] - r[1]);
    let step = (side(&ba).max(side(&bb)) / MASK_GRID).max(1.0);
    if !step.is_finite() {
        return 0.0;
    }
    // Grid points ((i + 0.5) * step, (j + 0.5) * step), shared by all counts,
    // inside `r` where `on` holds.
    let count = |r: [f32; 4], on: &dyn Fn(f32, f32) -> bool| -> usize {
        let cells = |lo: f32, hi: f32| {
            let first = (lo / step - 0.5).ceil().max(0.0) as i64;
            let last = (hi / step - 0.5).ceil().max(0.0) as i64;
            first..last
        };
        let mut n = 0;
        for j in cells(r[1], r[3]) {
            let y = (j as f32 + 0.5) * step;
            for i in cells(r[0], r[2]) {
                n += usize::from(on((i as f32 + 0.5) * step, y));
            }
        }
        n
    };
    let area_a = count(ba, &|x, y| a.mask_at(x, y) > 0.5);
    let area_b = count(bb, &|x, y| b.mask_at(x, y) > 0.5);
    let both = [
        ba[0].max(bb[0]),
        ba[1].max(bb[1]),
        ba[2].min(bb[2]),
        ba[3].min(bb[3]),
    ];
    let inter = count(both, &|x, y| a.mask_at(x, y) > 0.5 && b.mask_at(x, y) > 0.5);
    match area_a.min(area_b) {
        0 => 0.0,
        smaller => inter as f32 / smaller as f32,
    }
}

/// Mean distance between two people's shoulders and hips over the larger
/// torso length (either side assignment, whichever is closer); infinite if
/// undefined.
fn torso_distance(a: &Person, b: &Person) -> f32 {
    const TORSO: [usize; 4] = [11, 12, 23, 24];
    const SWAPPED: [usize; 4] = [12, 11, 24, 23];
    if a.landmarks.len() < NUM_LANDMARKS || b.landmarks.len() < NUM_LANDMARKS {
        return f32::INFINITY;
    }
    let torso_len = |p: &Person| {
        let l = &p.landmarks;
        let sh = [0.5 * (l[11].x + l[12].x), 0.5 * (l[11].y + l[12].y)];
        let hip = [0.5 * (l[23].x + l[24].x), 0.5 * (l[23].y + l[24].y)];
        (sh[0] - hip[0]).hypot(sh[1] - hip[1])
    };
    let scale = torso_len(a).max(torso_len(b));
    let mean = |other: [usize; 4]| {
        TORSO
            .iter()
            .zip(other)
            .map(|(&i, j)| {
                let (p, q) = (&a.landmarks[i], &b.landmarks[j]);
                (p.x - q.x).hypot(p.y - q.y)
            })
            .sum::<f32>()
            / 4.0
    };
    let d = mean(TORSO).min(mean(SWAPPED)) / scale;
    if d.is_finite() {
        d
    } else {
        f32::INFINITY
    }
}

/// Whether two landmark results are one person: the smaller mask lies mostly
/// inside the other ([`SAME_MASK_OVERLAP`]), or the torsos coincide
/// ([`SAME_TORSO_DISTANCE`]).
pub fn same_person(a: &Person, b: &Person, width: u32, height: u32) -> bool {
    torso_distance(a, b) < SAME_TORSO_DISTANCE
        || mask_overlap(a, b, width, height) >= SAME_MASK_OVERLAP
}
