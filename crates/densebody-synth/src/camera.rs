//! Perspective camera sampling and the person-centred square crop.
//!
//! Camera frame (OpenCV): x right, y down, z forward (metres). Pixel coordinates are
//! continuous with pixel (i, j) covering [i, i+1) x [j, j+1); its centre is (i+0.5, j+0.5).

use crate::config::Split;
use crate::vec3::{cross, normalize};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Virtual photo the crop is cut from (only its intrinsics matter: nothing is rendered at this size).
pub const PHOTO_WIDTH: f32 = 1024.0;
pub const PHOTO_HEIGHT: f32 = 768.0;

/// A pinhole camera for the square sample image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Focal lengths and principal point in sample-image pixels.
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// Image width and height (the sample resolution).
    pub width: usize,
    pub height: usize,
    /// World-to-camera rotation (row-major), world = canonical body frame.
    pub rotation: [[f32; 3]; 3],
    /// World-to-camera translation: p_cam = rotation * p_world + translation.
    pub translation: [f32; 3],
}

/// How the sample image was cut from the virtual photo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Crop {
    /// Virtual photo size and intrinsics (pixels).
    pub photo_width: f32,
    pub photo_height: f32,
    pub photo_focal: f32,
    /// Square crop box in photo pixels: x, y (top-left), side.
    pub x: f32,
    pub y: f32,
    pub side: f32,
    /// Sampled view: azimuth and elevation of the camera around the person,
    /// in-plane roll (radians) and distance to the person (metres).
    pub azimuth: f32,
    pub elevation: f32,
    pub roll: f32,
    pub distance: f32,
}

impl Camera {
    /// World point to camera frame.
    #[inline]
    pub fn to_camera(&self, p: [f32; 3]) -> [f32; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }

    /// Camera-frame point to pixel coordinates.
    #[inline]
    pub fn project(&self, pc: [f32; 3]) -> [f32; 2] {
        [
            self.fx * pc[0] / pc[2] + self.cx,
            self.fy * pc[1] / pc[2] + self.cy,
        ]
    }

    /// The camera centre in world coordinates.
    pub fn centre(&self) -> [f32; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        let mut c = [0.0; 3];
        for (i, ci) in c.iter_mut().enumerate() {
            *ci = -(r[0][i] * t[0] + r[1][i] * t[1] + r[2][i] * t[2]);
        }
        c
    }
}

/// The world-to-camera rotation and translation of a camera at `eye` looking at
/// `target`, world y up, rolled by `roll` radians about its view axis.
pub fn look_at(eye: [f32; 3], target: [f32; 3], roll: f32) -> ([[f32; 3]; 3], [f32; 3]) {
    let z = normalize([target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]]);
    let x0 = normalize(cross(z, [0.0, 1.0, 0.0]));
    let y0 = cross(z, x0);
    let (s, c) = roll.sin_cos();
    let x = [
        c * x0[0] + s * y0[0],
        c * x0[1] + s * y0[1],
        c * x0[2] + s * y0[2],
    ];
    let y = cross(z, x);
    let rotation = [x, y, z];
    let translation = [
        -(x[0] * eye[0] + x[1] * eye[1] + x[2] * eye[2]),
        -(y[0] * eye[0] + y[1] * eye[1] + y[2] * eye[2]),
        -(z[0] * eye[0] + z[1] * eye[1] + z[2] * eye[2]),
    ];
    (rotation, translation)
}

/// Samples a camera looking at the posed body and a square crop that centres it.
///
/// `verts` are the posed vertices (world). The crop is the body's projected bounding
/// box grown by `margin` of its larger side on each side; train crops get a little
/// scale and shift jitter (limbs may touch or cross the border), test crops none.
pub fn sample_camera(
    verts: &[[f32; 3]],
    resolution: usize,
    margin: f32,
    split: Split,
    rng: &mut impl Rng,
) -> (Camera, Crop) {
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for v in verts {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    let centre = [
        (lo[0] + hi[0]) * 0.5,
        (lo[1] + hi[1]) * 0.5,
        (lo[2] + hi[2]) * 0.5,
    ];
    let extent = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2))
        .sqrt()
        .max(0.1);
    let azimuth = rng.random_range(0.0..std::f32::consts::TAU);
    let elevation = rng.random_range(-10f32..35.0).to_radians();
    let roll = if rng.random::<f32>() < 0.7 {
        rng.random_range(-8f32..8.0).to_radians()
    } else {
        rng.random_range(-30f32..30.0).to_radians()
    };
    // Distance: from close (strong perspective) to far, never inside the body's extent.
    let distance = rng.random_range(1.6f32..6.0) * extent.max(1.0);
    let hfov = rng.random_range(25f32..70.0).to_radians();
    let photo_focal = PHOTO_WIDTH * 0.5 / (hfov * 0.5).tan();
    let eye = [
        centre[0] + distance * elevation.cos() * azimuth.sin(),
        centre[1] + distance * elevation.sin(),
        centre[2] + distance * elevation.cos() * azimuth.cos(),
    ];
    let (rotation, translation) = look_at(eye, centre, roll);
    // The person sits anywhere in the middle of the virtual photo (off-axis perspective).
    let shift = [
        rng.random_range(-0.25f32..0.25) * PHOTO_WIDTH,
        rng.random_range(-0.2f32..0.2) * PHOTO_HEIGHT,
    ];
    let photo = Camera {
        fx: photo_focal,
        fy: photo_focal,
        cx: PHOTO_WIDTH * 0.5 + shift[0],
        cy: PHOTO_HEIGHT * 0.5 + shift[1],
        width: PHOTO_WIDTH as usize,
        height: PHOTO_HEIGHT as usize,
        rotation,
        translation,
    };
    let (mut ulo, mut uhi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for v in verts {
        let p = photo.project(photo.to_camera(*v));
        for a in 0..2 {
            ulo[a] = ulo[a].min(p[a]);
            uhi[a] = uhi[a].max(p[a]);
        }
    }
    let size = (uhi[0] - ulo[0]).max(uhi[1] - ulo[1]).max(1.0);
    let mut side = size * (1.0 + 2.0 * margin);
    let mut mid = [(ulo[0] + uhi[0]) * 0.5, (ulo[1] + uhi[1]) * 0.5];
    if split == Split::Train {
        side *= rng.random_range(0.85f32..1.15);
        mid[0] += rng.random_range(-0.06f32..0.06) * side;
        mid[1] += rng.random_range(-0.06f32..0.06) * side;
    }
    let (bx, by) = (mid[0] - side * 0.5, mid[1] - side * 0.5);
    let k = resolution as f32 / side;
    let camera = Camera {
        fx: photo_focal * k,
        fy: photo_focal * k,
        cx: (photo.cx - bx) * k,
        cy: (photo.cy - by) * k,
        width: resolution,
        height: resolution,
        rotation,
        translation,
    };
    let crop = Crop {
        photo_width: PHOTO_WIDTH,
        photo_height: PHOTO_HEIGHT,
        photo_focal,
        x: bx,
        y: by,
        side,
        azimuth,
        elevation,
        roll,
        distance,
    };
    (camera, crop)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn test_crop_holds_the_whole_body_with_margin() {
        let verts: Vec<[f32; 3]> = (0..200)
            .map(|i| {
                let t = i as f32 / 200.0;
                [0.3 * (t * 40.0).sin(), 1.8 * t, 0.2 * (t * 17.0).cos()]
            })
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..50 {
            let (cam, _) = sample_camera(&verts, 256, 0.1, Split::Test, &mut rng);
            let (mut lo, mut hi) = (f32::MAX, f32::MIN);
            for v in &verts {
                let pc = cam.to_camera(*v);
                assert!(pc[2] > 0.5);
                let p = cam.project(pc);
                lo = lo.min(p[0].min(p[1]));
                hi = hi.max(p[0].max(p[1]));
            }
            assert!(
                lo >= 256.0 * 0.08 - 1e-2 && hi <= 256.0 * 0.92 + 1e-2,
                "{lo} {hi}"
            );
            let c = cam.centre();
            let back = cam.to_camera(c);
            assert!(back.iter().all(|x| x.abs() < 1e-3));
        }
    }
}
