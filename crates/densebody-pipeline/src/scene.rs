//! `--scene`: the people of one photo placed together in one world frame
//! (docs/export.md, "Scenes"). Each fit gives a body in metres, its rotation and
//! its place in its crop's map frame; a pinhole camera of nominal focal turns the
//! fit's scale into depth (a body spanning `k` photo pixels per metre stands at
//! `f / k`: `f H / h_px` for a person `H` metres tall, `h_px` pixels high). The
//! floor is fitted to the people's lowest points, and each person is moved along
//! the camera ray through their lowest point onto it, so the group stands on
//! one floor and still covers the photo where the people are.

use densebody_export::{Placement, SceneCamera};
use densebody_fit::FitResult;
use densebody_photo::CropBox;
use nalgebra::{Matrix3, Rotation3, SymmetricEigen, Vector3};
use serde::Serialize;

use crate::error::{PipelineError, Result};

/// A pinhole camera in photo pixels (x right, y down, looking along +z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pinhole {
    pub focal_px: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Pinhole {
    /// The nominal camera of a photo without known intrinsics (docs/crop-frame.md):
    /// a 50 mm lens on a 36 mm-wide frame across the photo's longer side
    /// (about 40 degrees), the principal point at the centre.
    pub fn nominal(width: u32, height: u32) -> Pinhole {
        Pinhole {
            focal_px: 50.0 / 36.0 * f64::from(width.max(height)),
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
            width,
            height,
        }
    }

    /// The unit ray through photo pixel `(u, v)`.
    fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new(
            (u - self.cx) / self.focal_px,
            (v - self.cy) / self.focal_px,
            1.0,
        )
        .normalize()
    }
}

/// One fitted person: the crop their map was predicted in and the fit.
pub struct FittedPerson<'a> {
    pub crop: CropBox,
    pub fit: &'a FitResult,
}

/// How the floor's direction was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FloorFrom {
    /// A plane through three or more people's lowest points, spread over the floor.
    Feet,
    /// The people's mean up direction (one or two people, or feet in a line).
    BodyUp,
}

/// Where one person stands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PersonPlace {
    /// World from the body model's frame.
    #[serde(skip)]
    pub placement: Placement,
    /// Depth of the body's origin from its size in the photo, before the floor
    /// snap (metres along the optical axis).
    pub depth_m: f64,
    /// The fitted, posed body's extent along the world's up axis, metres.
    pub height_m: f64,
    /// How far the floor snap moved the person, metres.
    pub floor_shift_m: f64,
    /// Whether the snap slid along the camera ray (true) or straight down / up
    /// (false: the ray meets the floor too obliquely or too far away).
    pub along_ray: bool,
}

/// The people in one world frame: +Y up (the floor's normal), the floor at
/// y = 0, the camera looking along -z (projected on the floor), origin on the
/// floor below the people's mean lowest point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenePlan {
    pub people: Vec<PersonPlace>,
    #[serde(skip)]
    pub camera: SceneCamera,
    pub pinhole: Pinhole,
    pub floor_from: FloorFrom,
    /// The camera's height over the floor, metres.
    pub camera_height_m: f64,
    /// How far the optical axis points below the horizon, degrees.
    pub camera_pitch_deg: f64,
    /// The camera's roll about its optical axis relative to the floor, degrees.
    pub camera_roll_deg: f64,
    /// The largest distance of a person's lowest point from the fitted floor
    /// before the snap, metres (how well the sizes and places agreed).
    pub floor_spread_m: f64,
}

/// Largest angle between the feet's plane and the people's up direction for
/// the plane to be taken, degrees.
const PLANE_MAX_TILT_DEG: f64 = 20.0;
/// The feet must spread this far (metres, second principal axis) to define a plane.
const PLANE_MIN_SPREAD_M: f64 = 0.3;
/// A snap along the ray may change the person's distance by this factor at most.
const RAY_SNAP_MAX_RATIO: f64 = 1.5;

/// Each person's rigid placement in camera axes (`x_cam = R x_model + t`) from
/// their fit and crop, the rotation corrected for the person's ray off the axis.
fn camera_pose(cam: &Pinhole, p: &FittedPerson) -> Result<(Matrix3<f64>, Vector3<f64>, f64)> {
    let fit = p.fit;
    let s = f64::from(fit.scale);
    // Photo pixels per metre at the person: map units are half the crop width.
    let px_per_m = s * p.crop.w / 2.0;
    if !(px_per_m.is_finite() && px_per_m > 0.0) {
        return Err(PipelineError::Failed(format!(
            "--scene: a fit of scale {s} cannot be placed"
        )));
    }
    let depth = cam.focal_px / px_per_m;
    let t = fit.translation.map(f64::from);
    let (u, v) = p.crop.norm_to_image(t[0], t[1]);
    let z = depth + t[2] / s;
    let origin = Vector3::new(
        (u - cam.cx) * z / cam.focal_px,
        (v - cam.cy) * z / cam.focal_px,
        z,
    );
    // The crop shows the body as seen along its ray; the fit read it as seen
    // along the optical axis.
    let to_ray = Rotation3::rotation_between(&Vector3::z(), &cam.ray(u, v))
        .map_or(Matrix3::identity(), |r| r.into_inner());
    let r = Matrix3::from_fn(|i, j| f64::from(fit.rotation[i][j]));
    Ok((to_ray * r, origin, depth))
}

/// The posed vertex lowest along `up` (camera axes), placed.
fn lowest(fit: &FitResult, r: &Matrix3<f64>, t: &Vector3<f64>, up: &Vector3<f64>) -> Vector3<f64> {
    fit.vertices_model
        .iter()
        .map(|v| r * Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])) + t)
        .min_by(|a, b| up.dot(a).total_cmp(&up.dot(b)))
        .unwrap_or(*t)
}

/// Places `people` (at least one) seen by `cam` on one floor.
pub fn place_people(cam: &Pinhole, people: &[FittedPerson]) -> Result<ScenePlan> {
    if people.is_empty() {
        return Err(PipelineError::Failed("--scene: nobody to place".into()));
    }
    let poses = people
        .iter()
        .map(|p| camera_pose(cam, p))
        .collect::<Result<Vec<_>>>()?;
    // Camera y is down: an upright body's +Y is camera -y.
    let mean_up: Vector3<f64> = poses.iter().map(|(r, _, _)| r * Vector3::y()).sum();
    let body_up = mean_up.try_normalize(1e-9).unwrap_or(-Vector3::y());
    let feet = |up: &Vector3<f64>| -> Vec<Vector3<f64>> {
        people
            .iter()
            .zip(&poses)
            .map(|(p, (r, t, _))| lowest(p.fit, r, t, up))
            .collect()
    };
    let (up, floor_from) = match feet_plane(&feet(&body_up), &body_up) {
        Some(n) => (n, FloorFrom::Feet),
        None => (body_up, FloorFrom::BodyUp),
    };
    let low = feet(&up);
    let mut heights: Vec<f64> = low.iter().map(|p| up.dot(p)).collect();
    let spread_of = |h: f64, hs: &[f64]| hs.iter().map(|x| (x - h).abs()).fold(0.0, f64::max);
    heights.sort_by(f64::total_cmp);
    let floor = heights[heights.len() / 2];
    let floor_spread_m = spread_of(floor, &heights);
    // Onto the floor {x : up . x = floor}.
    let mut places = Vec::with_capacity(people.len());
    let mut snapped_feet = Vec::with_capacity(people.len());
    let mut shifted = Vec::with_capacity(people.len());
    for (p, ((r, t, depth), foot)) in people.iter().zip(poses.iter().zip(&low)) {
        let ray = foot.normalize();
        let along = up.dot(&ray);
        let lambda = floor / along;
        let ratio = lambda / foot.norm();
        let along_ray =
            along.abs() > 1e-3 && (1.0 / RAY_SNAP_MAX_RATIO..=RAY_SNAP_MAX_RATIO).contains(&ratio);
        let shift = if along_ray {
            ray * lambda - foot
        } else {
            up * (floor - up.dot(foot))
        };
        snapped_feet.push(foot + shift);
        shifted.push((*r, t + shift));
        let extent = p
            .fit
            .vertices_model
            .iter()
            .map(|v| up.dot(&(r * Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
                (lo.min(y), hi.max(y))
            });
        places.push(PersonPlace {
            placement: Placement {
                rotation: [[0.0; 3]; 3],
                translation: [0.0; 3],
            },
            depth_m: *depth,
            height_m: extent.1 - extent.0,
            floor_shift_m: shift.norm(),
            along_ray,
        });
    }
    // World axes in camera coordinates: up, and the optical axis on the floor.
    let forward = Vector3::z() - up * up.dot(&Vector3::z());
    let z_world = -forward
        .try_normalize(1e-6)
        .unwrap_or_else(|| up.cross(&Vector3::x()).normalize());
    let x_world = up.cross(&z_world);
    let w = Matrix3::from_rows(&[x_world.transpose(), up.transpose(), z_world.transpose()]);
    let centre: Vector3<f64> = snapped_feet.iter().sum::<Vector3<f64>>() / people.len() as f64;
    let origin = centre - up * (up.dot(&centre) - floor);
    for (place, (r, t)) in places.iter_mut().zip(&shifted) {
        place.placement = placement(&(w * r), &(w * (t - origin)));
    }
    // glTF / USD cameras: local x right, y up, looking along -z.
    let flip = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
    let camera = SceneCamera {
        placement: placement(&(w * flip), &(w * -origin)),
        yfov: 2.0 * (f64::from(cam.height) / 2.0 / cam.focal_px).atan(),
        aspect: f64::from(cam.width) / f64::from(cam.height),
    };
    Ok(ScenePlan {
        people: places,
        camera,
        pinhole: *cam,
        floor_from,
        camera_height_m: -floor,
        camera_pitch_deg: (-up.z).asin().to_degrees(),
        camera_roll_deg: up.x.atan2(-up.y).to_degrees(),
        floor_spread_m,
    })
}

/// The unit normal (toward `up`) of the plane through `feet`, when they are three
/// or more, spread in two directions, and the plane is within
/// [`PLANE_MAX_TILT_DEG`] of level with the bodies.
fn feet_plane(feet: &[Vector3<f64>], up: &Vector3<f64>) -> Option<Vector3<f64>> {
    if feet.len() < 3 {
        return None;
    }
    let n = feet.len() as f64;
    let c: Vector3<f64> = feet.iter().sum::<Vector3<f64>>() / n;
    let cov: Matrix3<f64> = feet
        .iter()
        .map(|p| (p - c) * (p - c).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    let eig = SymmetricEigen::new(cov);
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    if eig.eigenvalues[order[1]].max(0.0).sqrt() < PLANE_MIN_SPREAD_M {
        return None;
    }
    let mut normal: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();

    if normal.dot(up) < 0.0 {
        normal = -normal;
    }
    (normal.dot(up).clamp(-1.0, 1.0).acos().to_degrees() < PLANE_MAX_TILT_DEG).then_some(normal)
}

fn placement(r: &Matrix3<f64>, t: &Vector3<f64>) -> Placement {
    Placement {
        rotation: [0, 1, 2].map(|i| [0, 1, 2].map(|j| r[(i, j)])),
        translation: [t.x, t.y, t.z],
    }
}

#[cfg(test)]
mod tests;
