//! A person's box in a photo, as the pose model finds it, `--bbox` gives it or a
//! benchmark names it; the network's crop is framed around it.

use densebody_photo::CropBox;
use serde::{Deserialize, Serialize};

/// A person's box: top-left corner `x, y` and size `w, h`, photo pixels.
///
/// Serialises as the array `[x, y, w, h]`: the JSON outputs and the benchmark
/// manifest had that shape before the type existed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "[f64; 4]", into = "[f64; 4]")]
pub struct PersonBox {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
}

impl PersonBox {
    pub const fn new(x: f64, y: f64, w: f64, h: f64) -> PersonBox {
        PersonBox { x, y, w, h }
    }

    /// `[x, y, w, h]`.
    pub const fn to_array(self) -> [f64; 4] {
        [self.x, self.y, self.w, self.h]
    }

    /// Whether all values are finite and the size positive.
    pub fn is_valid(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite()) && self.w > 0.0 && self.h > 0.0
    }

    pub fn area(&self) -> f64 {
        self.w * self.h
    }

    /// Intersection over union with `other`.
    pub fn iou(&self, other: &PersonBox) -> f64 {
        let iw = (self.x + self.w).min(other.x + other.w) - self.x.max(other.x);
        let ih = (self.y + self.h).min(other.y + other.h) - self.y.max(other.y);
        if iw <= 0.0 || ih <= 0.0 {
            return 0.0;
        }
        let inter = iw * ih;
        inter / (self.area() + other.area() - inter)
    }

    /// The same box in the photo mirrored left to right (`photo_width` pixels wide).
    pub fn mirrored(&self, photo_width: f64) -> PersonBox {
        PersonBox {
            x: photo_width - self.x - self.w,
            ..*self
        }
    }

    /// The network's square crop around the box, `margin` (a share of the larger
    /// side) on each side.
    pub fn crop(&self, margin: f64) -> CropBox {
        CropBox::around(self.x, self.y, self.w, self.h, margin)
    }
}

impl From<[f64; 4]> for PersonBox {
    fn from([x, y, w, h]: [f64; 4]) -> PersonBox {
        PersonBox { x, y, w, h }
    }
}

impl From<PersonBox> for [f64; 4] {
    fn from(b: PersonBox) -> [f64; 4] {
        b.to_array()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_boxes() {
        let a = PersonBox::new(0.0, 0.0, 10.0, 10.0);
        assert_eq!(a.iou(&a), 1.0);
        assert_eq!(a.iou(&PersonBox::new(10.0, 0.0, 10.0, 10.0)), 0.0);
        assert!((a.iou(&PersonBox::new(5.0, 0.0, 10.0, 10.0)) - 50.0 / 150.0).abs() < 1e-12);
    }

    #[test]
    fn serialises_as_an_array_and_mirrors() {
        let b = PersonBox::new(1.0, 2.0, 3.0, 4.0);
        assert_eq!(serde_json::to_string(&b).unwrap(), "[1.0,2.0,3.0,4.0]");
        let back: PersonBox = serde_json::from_str("[1.0,2.0,3.0,4.0]").unwrap();
        assert_eq!(back, b);
        assert_eq!(b.mirrored(10.0), PersonBox::new(6.0, 2.0, 3.0, 4.0));
        assert!(b.is_valid() && !PersonBox::new(0.0, 0.0, 0.0, 1.0).is_valid());
        assert!(!PersonBox::new(f64::NAN, 0.0, 1.0, 1.0).is_valid());
    }
}
