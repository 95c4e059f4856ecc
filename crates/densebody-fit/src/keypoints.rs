//! Validated keypoints of the guided fit: unseen landmarks zeroed, world landmarks
//! root-relative, the mirrored labelling, and the repair of single limb swaps.

use crate::guided::Keypoints;
use crate::landmarks::{idx, LANDMARK_MIRROR, NUM_LANDMARKS};
use crate::FitError;
use nalgebra::Vector3;

/// Validated keypoints (unseen ones with confidence 0 and zero coordinates).
#[derive(Debug, Clone)]
pub(crate) struct Obs {
    pub p2: [[f32; 2]; NUM_LANDMARKS],
    pub conf: [f32; NUM_LANDMARKS],
    /// Root-relative world landmarks (metres, camera axes).
    pub world: Option<[Vector3<f32>; NUM_LANDMARKS]>,
    /// Factors on the world term (`Keypoints::world_gain`, 1 without).
    pub world_gain: [f32; NUM_LANDMARKS],
}

impl Obs {
    pub fn new(kp: &Keypoints, min_conf: f32) -> Result<Obs, FitError> {
        if kp.points_2d.len() != NUM_LANDMARKS || kp.confidence.len() != NUM_LANDMARKS {
            return Err(FitError::Input(format!(
                "{} 2D landmarks and {} confidences, expected {NUM_LANDMARKS}",
                kp.points_2d.len(),
                kp.confidence.len()
            )));
        }
        let mut o = Obs {
            p2: [[0.0; 2]; NUM_LANDMARKS],
            conf: [0.0; NUM_LANDMARKS],
            world: None,
            world_gain: [1.0; NUM_LANDMARKS],
        };
        for l in 0..NUM_LANDMARKS {
            let c = kp.confidence[l];
            if !(c.is_finite() && c >= 0.0) {
                return Err(FitError::Input(format!("landmark {l}: confidence {c}")));
            }
            if c >= min_conf && c > 0.0 {
                let p = kp.points_2d[l];
                if p.iter().any(|x| !x.is_finite()) {
                    return Err(FitError::Input(format!(
                        "landmark {l} is seen (confidence {c}) but not finite"
                    )));
                }
                o.p2[l] = p;
                o.conf[l] = c.min(1.0);
            }
        }
        if let Some(g) = &kp.world_gain {
            if g.len() != NUM_LANDMARKS {
                return Err(FitError::Input(format!(
                    "{} world-term factors, expected {NUM_LANDMARKS}",
                    g.len()
                )));
            }
            for (l, &f) in g.iter().enumerate() {
                if !(f.is_finite() && f >= 0.0) {
                    return Err(FitError::Input(format!(
                        "landmark {l}: world-term factor {f}"
                    )));
                }
                o.world_gain[l] = f;
            }
        }
        if let Some(w) = &kp.world {
            if w.len() != NUM_LANDMARKS {
                return Err(FitError::Input(format!(
                    "{} world landmarks, expected {NUM_LANDMARKS}",
                    w.len()
                )));
            }
            if let Some(l) =
                (0..NUM_LANDMARKS).find(|&l| o.conf[l] > 0.0 && w[l].iter().any(|x| !x.is_finite()))
            {
                return Err(FitError::Input(format!(
                    "world landmark {l} is seen but not finite"
                )));
            }
            let v = |l: usize| {
                if o.conf[l] > 0.0 {
                    Vector3::from(w[l])
                } else {
                    Vector3::zeros()
                }
            };
            // Hip-centred by definition; re-centre on the hips when both are seen.
            let c = if o.conf[idx::L_HIP] > 0.0 && o.conf[idx::R_HIP] > 0.0 {
                (v(idx::L_HIP) + v(idx::R_HIP)) * 0.5
            } else {
                Vector3::zeros()
            };
            o.world = Some(std::array::from_fn(|l| {
                if o.conf[l] > 0.0 {
                    v(l) - c
                } else {
                    Vector3::zeros()
                }
            }));
        }
        Ok(o)
    }

    pub fn seen(&self) -> usize {
        self.conf.iter().filter(|&&c| c > 0.0).count()
    }

    /// Undoes left/right swaps of single limb pairs that break the bone lengths:
    /// down each limb chain (parents repaired first), a child pair is swapped when
    /// the crossed assignment fits the model's bone lengths (`rest`: model-frame
    /// landmarks) clearly better. World landmarks decide where given (3D lengths);
    /// else 2D, where only over-long bones count (foreshortening shortens them).
    pub fn repair_swaps(&self, rest: &[Vector3<f64>]) -> Obs {
        let mut o = self.clone();
        let seen = |o: &Obs, l: usize| o.conf[l] > 0.0;
        let pos = |o: &Obs, l: usize| -> Vector3<f64> {
            match &o.world {
                Some(w) => w[l].cast::<f64>(),
                None => Vector3::new(o.p2[l][0] as f64, o.p2[l][1] as f64, 0.0),
            }
        };
        // Units per model metre: the median ratio of observed to model bone lengths
        // (a swapped minority barely moves it).
        let mut ratios: Vec<f64> = [(11, 13), (13, 15), (23, 25), (25, 27)]
            .iter()
            .flat_map(|&(p, c)| [(p, c), (LANDMARK_MIRROR[p], LANDMARK_MIRROR[c])])
            .chain([(11, 12), (23, 24), (11, 23), (12, 24)])
            .filter(|&(p, c)| seen(&o, p) && seen(&o, c))
            .map(|(p, c)| (pos(&o, p) - pos(&o, c)).norm() / (rest[p] - rest[c]).norm().max(1e-9))
            .collect();
        if ratios.len() < 3 {
            return o;
        }
        ratios.sort_by(|a, b| a.total_cmp(b));
        let unit = ratios[ratios.len() / 2];
        if unit <= 1e-9 {
            return o;
        }
        let three_d = o.world.is_some();
        // Relative to at least 15 cm: short bones (hand, foot) are all noise.
        let e = |d: f64, len: f64| {
            let r = (d - len * unit) / (len.max(0.15) * unit) + 1.0;
            if three_d {
                (r - 1.0).powi(2)
            } else {
                (r - 1.15).max(0.0).powi(2)
            }
        };
        for (p, c) in LIMB_LINKS {
            let (pm, cm) = (LANDMARK_MIRROR[p], LANDMARK_MIRROR[c]);
            if ![p, c, pm, cm].iter().all(|&l| seen(&o, l)) {
                continue;
            }
            let len = (rest[c] - rest[p]).norm();
            let d = |a: usize, b: usize| (pos(&o, a) - pos(&o, b)).norm();
            let keep = e(d(p, c), len) + e(d(pm, cm), len);
            let swap = e(d(p, cm), len) + e(d(pm, c), len);
            if swap + 0.05 < 0.5 * keep {
                o.p2.swap(c, cm);
                o.conf.swap(c, cm);
                o.world_gain.swap(c, cm);
                if let Some(w) = o.world.as_mut() {
                    w.swap(c, cm);
                }
            }
        }
        o
    }

    /// The left/right-swapped labelling (positions unchanged).
    pub fn mirrored(&self) -> Obs {
        Obs {
            p2: std::array::from_fn(|l| self.p2[LANDMARK_MIRROR[l]]),
            conf: std::array::from_fn(|l| self.conf[LANDMARK_MIRROR[l]]),
            world_gain: std::array::from_fn(|l| self.world_gain[LANDMARK_MIRROR[l]]),
            world: self
                .world
                .map(|w| std::array::from_fn(|l| w[LANDMARK_MIRROR[l]])),
        }
    }
}

/// The landmark a limb landmark hangs from ([`LIMB_LINKS`], either side): knee
/// from hip, ankle from knee, heel and foot from ankle, elbow from shoulder, wrist
/// from elbow, hand points from wrist.
pub(crate) fn limb_parent(l: usize) -> Option<usize> {
    LIMB_LINKS.iter().find_map(|&(p, c)| {
        if c == l {
            Some(p)
        } else if LANDMARK_MIRROR[c] == l {
            Some(LANDMARK_MIRROR[p])
        } else {
            None
        }
    })
}

/// Limb links (parent landmark, child landmark), left side, parents first.
const LIMB_LINKS: [(usize, usize); 10] = [
    (11, 13),
    (13, 15),
    (15, 17),
    (15, 19),
    (15, 21),
    (23, 25),
    (25, 27),
    (27, 29),
    (27, 31),
    (29, 31),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limb_parents_run_down_both_sides() {
        let cases = [
            (25, Some(23)),
            (26, Some(24)),
            (27, Some(25)),
            (28, Some(26)),
            (31, Some(27)),
            (32, Some(28)),
            (30, Some(28)),
            (13, Some(11)),
            (16, Some(14)),
            (21, Some(15)),
            (22, Some(16)),
            (0, None),
            (11, None),
            (23, None),
        ];
        for (l, want) in cases {
            assert_eq!(limb_parent(l), want, "landmark {l}");
        }
        // Parents come before children: a chain can be walked in index order.
        for l in 0..NUM_LANDMARKS {
            if let Some(p) = limb_parent(l) {
                assert!(p < l, "{p} -> {l}");
            }
        }
    }
}
