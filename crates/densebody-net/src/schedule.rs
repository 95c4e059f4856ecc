//! Learning-rate schedule: linear warm-up, then cosine decay to a floor. The rate is
//! a pure function of the step, so a resumed run follows the same schedule exactly.

use serde::{Deserialize, Serialize};

/// Warm-up + cosine schedule over `total_steps`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LrSchedule {
    /// Peak learning rate (reached at the end of the warm-up).
    pub base_lr: f32,
    /// Steps of linear warm-up from `base_lr / warmup_steps` to `base_lr`.
    pub warmup_steps: u64,
    /// Length of the schedule; steps past it keep the final rate.
    pub total_steps: u64,
    /// Final rate as a fraction of `base_lr` (1 = constant after warm-up).
    pub final_fraction: f32,
}

impl LrSchedule {
    /// A constant rate (the paper's Adam 1e-4).
    pub fn constant(lr: f32) -> Self {
        LrSchedule {
            base_lr: lr,
            warmup_steps: 0,
            total_steps: 0,
            final_fraction: 1.0,
        }
    }

    /// Checks that the numbers make sense; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.base_lr.is_finite() && self.base_lr > 0.0) {
            return Err(format!("learning rate {} must be positive", self.base_lr));
        }
        if !(0.0..=1.0).contains(&self.final_fraction) {
            return Err(format!(
                "final learning-rate fraction {} is outside 0..=1",
                self.final_fraction
            ));
        }
        Ok(())
    }

    /// The rate of step `step` (0-based: the first update uses `lr_at(0)`).
    pub fn lr_at(&self, step: u64) -> f32 {
        if step < self.warmup_steps {
            return self.base_lr * (step + 1) as f32 / self.warmup_steps as f32;
        }
        let decay = self.total_steps.saturating_sub(self.warmup_steps);
        if decay == 0 {
            return self.base_lr
                * if self.total_steps == 0 {
                    1.0
                } else {
                    self.final_fraction
                };
        }
        let t = ((step - self.warmup_steps) as f64 / decay as f64).min(1.0);
        let cos = 0.5 * (1.0 + (std::f64::consts::PI * t).cos());
        let f = self.final_fraction as f64 + (1.0 - self.final_fraction as f64) * cos;
        (self.base_lr as f64 * f) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine() {
        let s = LrSchedule {
            base_lr: 1e-3,
            warmup_steps: 10,
            total_steps: 110,
            final_fraction: 0.1,
        };
        assert!((s.lr_at(0) - 1e-4).abs() < 1e-9);
        assert!((s.lr_at(9) - 1e-3).abs() < 1e-9);
        assert!(
            (s.lr_at(10) - 1e-3).abs() < 1e-9,
            "decay starts at the peak"
        );
        // Half-way through the decay: (1 + 0.1) / 2 of the peak.
        assert!((s.lr_at(60) - 0.55e-3).abs() < 1e-8, "{}", s.lr_at(60));
        assert!((s.lr_at(110) - 1e-4).abs() < 1e-9);
        assert_eq!(s.lr_at(1000), s.lr_at(110), "the floor holds after the end");
        for k in 10..110 {
            assert!(s.lr_at(k + 1) <= s.lr_at(k), "monotone decay at {k}");
        }
    }

    #[test]
    fn constant_and_validation() {
        let s = LrSchedule::constant(1e-4);
        assert_eq!(s.lr_at(0), 1e-4);
        assert_eq!(s.lr_at(12345), 1e-4);
        assert!(s.validate().is_ok());
        assert!(LrSchedule::constant(0.0).validate().is_err());
        assert!(LrSchedule {
            final_fraction: 2.0,
            ..s
        }
        .validate()
        .is_err());
    }
}
