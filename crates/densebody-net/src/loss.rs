//! The DenseBody training loss: per-pixel weighted L1 on the UV position map plus
//! lambda x total variation restricted to pairs of neighbouring texels of the same
//! body part (so smoothing never blends across a part or island border).
//!
//! Maps are NHWC f32: `B x R x R x 3`, row-major. The weight mask (`R x R`) is 0 on
//! texels outside the UV layout; the uvmap crate builds it (inverse part area, extra
//! weight near joints, mean 1 over valid texels).

/// Precomputed loss configuration for one UV layout and resolution.
#[derive(Debug, Clone)]
pub struct MapLoss {
    /// Map resolution R.
    pub resolution: usize,
    /// Per-texel L1 weight, `R * R`, 0 on invalid texels.
    pub weight: Vec<f32>,
    /// Neighbouring texel pairs (horizontal and vertical) inside one part.
    pub tv_pairs: Vec<(u32, u32)>,
    /// Weight of the total-variation term.
    pub tv_lambda: f32,
    /// Relative L1 weight of the map's x, y and z (depth) channels.
    pub channel_weight: [f32; 3],
    weight_sum: f32,
}

/// Loss value and its parts for one batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossValue {
    pub total: f32,
    pub l1: f32,
    pub tv: f32,
}

/// Errors building a loss.
#[derive(Debug, thiserror::Error)]
pub enum LossError {
    #[error("loss mask has {got} texels, expected {expected} for resolution {resolution}")]
    MaskSize {
        got: usize,
        expected: usize,
        resolution: usize,
    },
    #[error("loss weight mask has no positive weight")]
    EmptyMask,
    #[error("loss weight mask contains a negative or non-finite value")]
    BadWeight,
}

impl MapLoss {
    /// Builds the loss from a weight mask and a per-texel part id (`None` = invalid texel).
    pub fn new(
        resolution: usize,
        weight: Vec<f32>,
        part: &[Option<u16>],
        tv_lambda: f32,
    ) -> Result<Self, LossError> {
        let n = resolution * resolution;
        for got in [weight.len(), part.len()] {
            if got != n {
                return Err(LossError::MaskSize {
                    got,
                    expected: n,
                    resolution,
                });
            }
        }
        if weight.iter().any(|w| !w.is_finite() || *w < 0.0) {
            return Err(LossError::BadWeight);
        }
        let weight_sum: f32 = weight.iter().sum();
        if weight_sum <= 0.0 {
            return Err(LossError::EmptyMask);
        }
        let mut tv_pairs = Vec::new();
        for y in 0..resolution {
            for x in 0..resolution {
                let p = y * resolution + x;
                let Some(pp) = part[p] else { continue };
                if x + 1 < resolution && part[p + 1] == Some(pp) {
                    tv_pairs.push((p as u32, (p + 1) as u32));
                }
                if y + 1 < resolution && part[p + resolution] == Some(pp) {
                    tv_pairs.push((p as u32, (p + resolution) as u32));
                }
            }
        }
        Ok(MapLoss {
            resolution,
            weight,
            tv_pairs,
            tv_lambda,
            channel_weight: [1.0; 3],
            weight_sum,
        })
    }

    /// The loss with the depth (z) channel's L1 weighted `w` against 1 for x and y.
    /// The L1 term stays a weighted mean (divided by the channel weights' sum).
    pub fn with_depth_weight(mut self, w: f32) -> Result<Self, LossError> {
        if !w.is_finite() || w <= 0.0 {
            return Err(LossError::BadWeight);
        }
        self.channel_weight = [1.0, 1.0, w];
        Ok(self)
    }

    /// Loss of a batch and its gradient with respect to `pred` (written to `grad`,
    /// same layout as `pred`). The L1 term is the weighted mean absolute error per
    /// channel; the TV term is the mean absolute difference over same-part pairs.
    pub fn evaluate(&self, pred: &[f32], target: &[f32], grad: &mut [f32]) -> LossValue {
        let texels = self.resolution * self.resolution;
        let per_sample = texels * 3;
        assert_eq!(
            pred.len(),
            target.len(),
            "prediction and target sizes differ"
        );
        assert_eq!(
            pred.len(),
            grad.len(),
            "prediction and gradient sizes differ"
        );
        assert_eq!(
            pred.len() % per_sample,
            0,
            "map size is not a multiple of R*R*3"
        );
        let batch = pred.len() / per_sample;
        let cw = self.channel_weight;
        let l1_norm = 1.0 / (batch as f32 * self.weight_sum * (cw[0] + cw[1] + cw[2]));
        let tv_norm = if self.tv_pairs.is_empty() {
            0.0
        } else {
            self.tv_lambda / (batch as f32 * self.tv_pairs.len() as f32 * 3.0)
        };
        let mut l1 = 0.0f64;
        let mut tv = 0.0f64;
        for b in 0..batch {
            let off = b * per_sample;
            let p = &pred[off..off + per_sample];
            let t = &target[off..off + per_sample];
            let g = &mut grad[off..off + per_sample];
            for i in 0..texels {
                let w = self.weight[i];
                for (c, &wch) in cw.iter().enumerate() {
                    let k = i * 3 + c;
                    if w == 0.0 {
                        g[k] = 0.0;
                        continue;
                    }
                    let d = p[k] - t[k];
                    let wc = w * wch;
                    l1 += (wc * d.abs()) as f64;
                    g[k] = wc * l1_norm * sign(d);
                }
            }
            if tv_norm != 0.0 {
                for &(a, c2) in &self.tv_pairs {
                    let (a, c2) = (a as usize * 3, c2 as usize * 3);
                    for c in 0..3 {
                        let d = p[a + c] - p[c2 + c];
                        tv += d.abs() as f64;
                        let s = tv_norm * sign(d);
                        g[a + c] += s;
                        g[c2 + c] -= s;
                    }
                }
            }
        }
        let l1 = (l1 * l1_norm as f64) as f32;
        let tv = (tv * tv_norm as f64) as f32;
        LossValue {
            total: l1 + tv,
            l1,
            tv,
        }
    }
}

fn sign(d: f32) -> f32 {
    if d > 0.0 {
        1.0
    } else if d < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2x2 map: texels 0,1 part 0; texel 2 part 1; texel 3 invalid.
    fn tiny() -> MapLoss {
        MapLoss::new(
            2,
            vec![1.0, 1.0, 2.0, 0.0],
            &[Some(0), Some(0), Some(1), None],
            0.5,
        )
        .unwrap()
    }

    #[test]
    fn tv_pairs_stay_inside_parts() {
        let l = tiny();
        // Only the horizontal pair (0, 1) shares a part; (0, 2) crosses parts, 1-3 and 2-3 touch invalid.
        assert_eq!(l.tv_pairs, vec![(0, 1)]);
    }

    #[test]
    fn hand_computed_values() {
        let l = tiny();
        let target = vec![0.0; 12];
        let mut pred = vec![0.0; 12];
        pred[0] = 1.0; // texel 0, x
        pred[6] = -2.0; // texel 2, x (weight 2)
        pred[9] = 5.0; // texel 3 is invalid: ignored by L1
        let mut grad = vec![0.0; 12];
        let v = l.evaluate(&pred, &target, &mut grad);
        // L1 = (1*1 + 2*2) / (weight_sum 4 * 3 channels) = 5/12
        assert!((v.l1 - 5.0 / 12.0).abs() < 1e-6, "{v:?}");
        // TV: pair (0,1): |1-0| on x only; lambda 0.5 / (1 pair * 3) -> 1/6
        assert!((v.tv - 1.0 / 6.0).abs() < 1e-6, "{v:?}");
        assert!((v.total - (v.l1 + v.tv)).abs() < 1e-7);
        assert_eq!(grad[9], 0.0, "invalid texel gets no gradient");
        assert!((grad[6] - (-2.0 / 12.0)).abs() < 1e-6);
        // texel 0 x: L1 1/12 + TV 1/6
        assert!((grad[0] - (1.0 / 12.0 + 1.0 / 6.0)).abs() < 1e-6);
        // texel 1 x: TV pulls it up: -1/6
        assert!((grad[3] + 1.0 / 6.0).abs() < 1e-6);
    }

    #[test]
    fn depth_weight_scales_the_z_channel_only() {
        let l = MapLoss::new(
            2,
            vec![1.0, 1.0, 2.0, 0.0],
            &[Some(0), Some(0), Some(1), None],
            0.0,
        )
        .unwrap()
        .with_depth_weight(2.0)
        .unwrap();
        let target = vec![0.0; 12];
        let mut pred = vec![0.0; 12];
        pred[0] = 1.0; // texel 0, x
        pred[2] = 1.0; // texel 0, z
        let mut grad = vec![0.0; 12];
        let v = l.evaluate(&pred, &target, &mut grad);
        // (1 * 1 + 2 * 1) / (weight_sum 4 * channel weights 1 + 1 + 2)
        assert!((v.l1 - 3.0 / 16.0).abs() < 1e-6, "{v:?}");
        assert!((grad[0] - 1.0 / 16.0).abs() < 1e-7);
        assert!((grad[2] - 2.0 / 16.0).abs() < 1e-7);
        let base = tiny();
        for w in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert!(base.clone().with_depth_weight(w).is_err(), "{w}");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let r = 4;
        let weight: Vec<f32> = (0..16)
            .map(|i| {
                if i % 5 == 4 {
                    0.0
                } else {
                    0.5 + (i % 3) as f32
                }
            })
            .collect();
        let part: Vec<Option<u16>> = (0..16)
            .map(|i| {
                if i % 5 == 4 {
                    None
                } else {
                    Some((i / 8) as u16)
                }
            })
            .collect();
        let l = MapLoss::new(r, weight, &part, 0.3).unwrap();
        let n = 2 * r * r * 3;
        let pred: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.13 + 0.01)
            .collect();
        let target: Vec<f32> = (0..n).map(|i| ((i * 17 % 7) as f32 - 3.0) * 0.11).collect();
        let mut grad = vec![0.0; n];
        l.evaluate(&pred, &target, &mut grad);
        let mut scratch = vec![0.0; n];
        let h = 1e-3f32;
        for k in (0..n).step_by(7) {
            let mut p1 = pred.clone();
            p1[k] += h;
            let mut p0 = pred.clone();
            p0[k] -= h;
            let fd = (l.evaluate(&p1, &target, &mut scratch).total
                - l.evaluate(&p0, &target, &mut scratch).total)
                / (2.0 * h);
            assert!(
                (fd - grad[k]).abs() < 2e-3,
                "k={k}: fd {fd} vs analytic {}",
                grad[k]
            );
        }
    }

    #[test]
    fn rejects_bad_masks() {
        assert!(matches!(
            MapLoss::new(2, vec![1.0; 3], &[None; 4], 0.1),
            Err(LossError::MaskSize { .. })
        ));
        assert!(matches!(
            MapLoss::new(2, vec![0.0; 4], &[None; 4], 0.1),
            Err(LossError::EmptyMask)
        ));
        assert!(matches!(
            MapLoss::new(2, vec![f32::NAN, 1.0, 1.0, 1.0], &[None; 4], 0.1),
            Err(LossError::BadWeight)
        ));
    }
}
