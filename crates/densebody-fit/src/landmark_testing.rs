//! Synthetic keypoint scenes for the guided fit's tests and benchmarks: a proxy
//! landmark regressor built from a model's joints (a stand-in until a learned one
//! exists), scenes made by posing the model and projecting its regressed landmarks,
//! and the Procrustes-aligned joint error.

use crate::guided_init::crop_flip;
use crate::landmarks::{LandmarkRegressor, LANDMARK_MIRROR, NUM_LANDMARKS};
use crate::{FitError, Keypoints};
use densebody_body::{BodyModel, Pose};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Vertices per proxy landmark.
const PROXY_TERMS: usize = 12;

/// A landmark regressor made from the model's rest joints: each landmark is an
/// anchor point (a SMPL-24 joint plus an offset, or a head-surface extreme for the
/// face), represented by its nearest vertices with Gaussian weights. Not BlazePose's
/// definition; a well-defined stand-in for tests.
pub fn proxy_regressor(model: &BodyModel) -> Result<LandmarkRegressor, FitError> {
    let rest = model.rest_joints(model.smpl24.rig, &[])?;
    let j = model.smpl24_joints(&rest);
    if j.len() != 24 {
        return Err(FitError::Model("the model has no SMPL-24 joints".into()));
    }
    let v = |i: usize| Vector3::from(j[i]);
    let tmpl: Vec<Vector3<f32>> = model.template.iter().map(|p| Vector3::from(*p)).collect();
    // Face: the front-most template vertex near the head joint's height is the nose.
    let head = v(15);
    let nose = tmpl
        .iter()
        .filter(|p| (p.y - head.y).abs() < 0.08 && p.x.abs() < 0.05 && p.y > v(12).y)
        .max_by(|a, b| a.z.total_cmp(&b.z))
        .copied()
        .unwrap_or(head + Vector3::new(0.0, 0.0, 0.1));
    let side = |x: f32| Vector3::new(x, 0.0, 0.0);
    let hand = |w: usize, h: usize, off: Vector3<f32>| v(h) + (v(h) - v(w)) * 0.6 + off;
    let heel = |a: usize| v(a) + Vector3::new(0.0, -0.04, -0.05);
    let toe = |f: usize| v(f) + Vector3::new(0.0, -0.01, 0.04);
    let ear = |s: f32| head + Vector3::new(s * 0.07, 0.0, -0.01);
    let anchors: [Vector3<f32>; NUM_LANDMARKS] = [
        nose,
        nose + Vector3::new(0.015, 0.03, -0.02),
        nose + Vector3::new(0.03, 0.03, -0.025),
        nose + Vector3::new(0.045, 0.03, -0.035),
        nose + Vector3::new(-0.015, 0.03, -0.02),
        nose + Vector3::new(-0.03, 0.03, -0.025),
        nose + Vector3::new(-0.045, 0.03, -0.035),
        ear(1.0),
        ear(-1.0),
        nose + Vector3::new(0.025, -0.045, -0.015),
        nose + Vector3::new(-0.025, -0.045, -0.015),
        v(16) + Vector3::new(0.0, 0.03, 0.0),
        v(17) + Vector3::new(0.0, 0.03, 0.0),
        v(18),
        v(19),
        v(20),
        v(21),
        hand(20, 22, Vector3::new(0.0, 0.0, -0.02)),
        hand(21, 23, Vector3::new(0.0, 0.0, -0.02)),
        hand(20, 22, Vector3::new(0.0, 0.0, 0.02)),
        hand(21, 23, Vector3::new(0.0, 0.0, 0.02)),
        v(20) + (v(22) - v(20)) * 0.5 + Vector3::new(0.0, 0.0, 0.04),
        v(21) + (v(23) - v(21)) * 0.5 + Vector3::new(0.0, 0.0, 0.04),
        v(1) - side(0.015),
        v(2) + side(0.015),
        v(4),
        v(5),
        v(7) + Vector3::new(0.0, 0.02, 0.0),
        v(8) + Vector3::new(0.0, 0.02, 0.0),
        heel(7),
        heel(8),
        toe(10),
        toe(11),
    ];
    let terms = anchors
        .iter()
        .map(|a| {
            let mut d: Vec<(f32, u32)> = tmpl
                .iter()
                .enumerate()
                .map(|(i, p)| ((p - a).norm_squared(), i as u32))
                .collect();
            let k = PROXY_TERMS.min(d.len());
            d.select_nth_unstable_by(k - 1, |x, y| x.0.total_cmp(&y.0));
            d.truncate(k);
            let s2 = d.iter().map(|x| x.0).fold(0.0f32, f32::max).max(1e-8);
            let w: Vec<f32> = d.iter().map(|x| (-x.0 / s2).exp()).collect();
            let sum: f32 = w.iter().sum();
            d.iter().zip(&w).map(|(x, &wi)| (x.1, wi / sum)).collect()
        })
        .collect();
    LandmarkRegressor::new(
        &model.name,
        model.num_vertices(),
        terms,
        "proxy: nearest vertices of joint-based anchors (tests only)",
    )
}

/// How to draw a scene.
#[derive(Debug, Clone)]
pub struct SceneSpec {
    /// Body turn about its up axis (added to the pose's root), radians.
    pub yaw: f32,
    /// Camera roll, radians.
    pub roll: f32,
    /// Map units per metre.
    pub scale: f32,
    /// Gaussian 2D noise per axis, map units.
    pub noise: f32,
    /// Probability that a left/right landmark pair is swapped.
    pub swap_fraction: f32,
    /// Swap every left/right label (a front/back confusion).
    pub swap_all: bool,
    /// Landmarks whose left/right pair is swapped (both labels).
    pub swap_pairs: Vec<usize>,
    /// Landmarks reported where their left/right partner is (one wrong label).
    pub duplicate: Vec<usize>,
    /// Fraction of landmarks left unseen (confidence 0, coordinates NaN).
    pub unseen_fraction: f32,
    /// Landmarks forced unseen.
    pub unseen: Vec<usize>,
    /// Give world landmarks.
    pub world: bool,
    /// Gaussian noise on the world landmarks, metres.
    pub world_noise_m: f32,
    /// The world landmarks' scale (they carry no body size).
    pub world_scale: f32,
}

impl Default for SceneSpec {
    fn default() -> Self {
        SceneSpec {
            yaw: 0.0,
            roll: 0.0,
            scale: 0.9,
            noise: 0.0,
            swap_fraction: 0.0,
            swap_all: false,
            swap_pairs: Vec::new(),
            duplicate: Vec::new(),
            unseen_fraction: 0.0,
            unseen: Vec::new(),
            world: true,
            world_noise_m: 0.0,
            world_scale: 1.0,
        }
    }
}

/// A scene: the truth (input frame) and the keypoints handed to the fit.
#[derive(Debug, Clone)]
pub struct Scene {
    pub keypoints: Keypoints,
    /// Posed vertices, input (map) frame.
    pub vertices: Vec<[f32; 3]>,
    /// Regressed landmarks, input frame (true labels).
    pub landmarks: Vec<[f32; 3]>,
    /// SMPL-24 joints, input frame.
    pub smpl24: Vec<[f32; 3]>,
    /// Map units per metre.
    pub scale: f32,
    /// Rotation model -> map frame (row-major); the body's orientation in the map
    /// frame is this times the pose's root rotation.
    pub rotation: [[f32; 3]; 3],
    pub pose: Pose,
    pub beta: Vec<f32>,
}

/// Poses `model` (shape `beta`, `pose` with its root turned by `spec.yaw`), places
/// it in the map frame (root at the origin, crop camera axes, `spec.roll`) and
/// observes its regressed landmarks as `spec` says.
pub fn landmark_scene(
    model: &BodyModel,
    reg: &LandmarkRegressor,
    beta: &[f32],
    pose: &Pose,
    spec: &SceneSpec,
    seed: u64,
) -> Result<Scene, FitError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pose = pose.clone();
    pose.translation = [0.0; 3];
    let root = Rotation3::new(Vector3::from(pose.rotations[0]));
    let r = (Rotation3::from_axis_angle(&Vector3::y_axis(), spec.yaw) * root).scaled_axis();
    pose.rotations[0] = [r.x, r.y, r.z];
    let posed = model.pose(model.fit_rig, beta, &pose)?;
    let rot: Matrix3<f32> = Rotation3::from_axis_angle(&Vector3::z_axis(), spec.roll).matrix()
        * crop_flip().cast::<f32>();
    let s = spec.scale;
    let g0 = Vector3::from(posed.joints[0]);
    let map = |p: &[f32; 3]| {
        let q = rot * (Vector3::from(*p) - g0) * s;
        [q.x, q.y, q.z]
    };
    let vertices: Vec<[f32; 3]> = posed.vertices.iter().map(map).collect();
    let smpl24 = model.smpl24_joints(&posed.joints).iter().map(map).collect();
    let landmarks = reg.apply(&vertices);
    let lm_model = reg.apply(&posed.vertices);
    let hip = (Vector3::from(lm_model[23]) + Vector3::from(lm_model[24])) * 0.5;
    let gauss =
        |sd: f32| Normal::new(0.0f32, sd.max(0.0)).map_err(|e| FitError::Input(e.to_string()));
    let (gn, gw) = (gauss(spec.noise)?, gauss(spec.world_noise_m)?);
    let mut p2: Vec<[f32; 2]> = landmarks
        .iter()
        .map(|p| [p[0] + gn.sample(&mut rng), p[1] + gn.sample(&mut rng)])
        .collect();
    let mut world: Vec<[f32; 3]> = lm_model
        .iter()
        .map(|p| {
            let q = rot * (Vector3::from(*p) - hip) * spec.world_scale;
            [0, 1, 2].map(|a| q[a] + gw.sample(&mut rng))
        })
        .collect();
    let mut conf = vec![0.9f32; NUM_LANDMARKS];
    for (l, &m) in LANDMARK_MIRROR.iter().enumerate() {
        let listed = spec.swap_pairs.contains(&l) || spec.swap_pairs.contains(&m);
        if m > l && (spec.swap_all || listed || rng.random::<f32>() < spec.swap_fraction) {
            p2.swap(l, m);
            world.swap(l, m);
        }
    }
    for &l in &spec.duplicate {
        if l < NUM_LANDMARKS {
            p2[l] = p2[LANDMARK_MIRROR[l]];
            world[l] = world[LANDMARK_MIRROR[l]];
        }
    }
    for l in 0..NUM_LANDMARKS {
        if spec.unseen.contains(&l) || rng.random::<f32>() < spec.unseen_fraction {
            conf[l] = 0.0;
            p2[l] = [f32::NAN; 2];
            world[l] = [f32::NAN; 3];
        }
    }
    Ok(Scene {
        keypoints: Keypoints {
            points_2d: p2,
            confidence: conf,
            world: spec.world.then_some(world),
            world_gain: None,
        },
        vertices,
        landmarks,
        smpl24,
        scale: s,
        rotation: [0, 1, 2].map(|i| [0, 1, 2].map(|j| rot[(i, j)])),
        pose,
        beta: beta.to_vec(),
    })
}

/// Mean joint error after the best similarity (Procrustes with scale) from `a` onto
/// `b`, millimetres for `units_per_m` input units per metre.
pub fn procrustes_mpjpe_mm(a: &[[f32; 3]], b: &[[f32; 3]], units_per_m: f32) -> f32 {
    let n = a.len().min(b.len());
    if n == 0 {
        return f32::NAN;
    }
    let pa: Vec<Vector3<f64>> = a[..n].iter().map(|p| Vector3::from(*p).cast()).collect();
    let pb: Vec<Vector3<f64>> = b[..n].iter().map(|p| Vector3::from(*p).cast()).collect();
    let ca = pa.iter().sum::<Vector3<f64>>() / n as f64;
    let cb = pb.iter().sum::<Vector3<f64>>() / n as f64;
    let mut m = Matrix3::zeros();
    let mut va = 0.0;
    for (x, y) in pa.iter().zip(&pb) {
        m += (y - cb) * (x - ca).transpose();
        va += (x - ca).norm_squared();
    }
    let svd = m.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return f32::NAN;
    };
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let sv = svd.singular_values;
    let s = (sv[0] + sv[1] + d[(2, 2)] * sv[2]) / va.max(1e-300);
    let err: f64 = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (r * (x - ca) * s + cb - y).norm())
        .sum::<f64>()
        / n as f64;
    (err / units_per_m as f64 * 1000.0) as f32
}
