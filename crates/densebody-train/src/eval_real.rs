//! The real-photo 3D benchmark (`densebody eval --real DIR`, docs/evaluation.md):
//! photos with motion-capture joints, run through the whole pipeline as
//! `reconstruct` runs them, scored on the 12 limb joints against the truth and
//! beside two baselines on the same joints: the true skeleton laid flat at one
//! depth, and the pose model's world landmarks.
//!
//! Frames: the truth is in the camera frame. The fit is in the crop's view frame
//! (the map is aligned with the photo around the person), so the truth is turned
//! by the rotation taking the ray through its root (the hips' midpoint) onto the
//! optical axis before it is compared; both sides are then made root-relative.

use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

use densebody_body::landmarks::{LANDMARK_MIRROR, LANDMARK_NAMES};
use densebody_body::SMPL24_NAMES;
use densebody_photo::Photo;
use densebody_pipeline::{
    Outcome, PersonBox, PersonChoice, Pipeline, PipelineError, PipelineOptions, PoseModelChoice,
    ReconstructOptions,
};
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::metrics::{mean_distance, procrustes_align};
use crate::TrainError;

/// The manifest's file name inside the benchmark folder.
pub const REAL_MANIFEST: &str = "real3d.json";
/// The manifest's `format`.
pub const REAL_FORMAT: &str = "densebody-real3d-v1";

/// The 33 BlazePose landmarks of the limb joints, in [`LIMB_JOINTS`] order.
const LIMB_LANDMARKS: [usize; 12] = [11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28];

/// The 12 limb joints the benchmark scores, by name (the SMPL-style joints and
/// the landmarks share these names): shoulders, elbows, wrists, hips, knees,
/// ankles, left before right. The mocap's joints are marker-derived and sit
/// elsewhere than the body model's (the hips most), which is why the table also
/// carries a floor.
pub const LIMB_JOINTS: [&str; 12] = {
    let mut names = [""; 12];
    let mut k = 0;
    while k < 12 {
        names[k] = LANDMARK_NAMES[LIMB_LANDMARKS[k]];
        k += 1;
    }
    names
};

/// Indices of the hips in [`LIMB_JOINTS`] (their midpoint is the root).
const HIPS: [usize; 2] = [6, 7];

/// The limb bones (parent, child) in [`LIMB_JOINTS`] indices: upper arms,
/// forearms, thighs, shins.
const BONES: [(usize, usize); 8] = [
    (0, 2),
    (1, 3),
    (2, 4),
    (3, 5),
    (6, 8),
    (7, 9),
    (8, 10),
    (9, 11),
];

/// A bone counts in the depth-order figures when its true change in depth is at
/// least this (metres): shorter ones are side-on, where either order is right.
pub const ORDER_MIN_DEPTH_M: f64 = 0.05;

/// The manifest as read (other keys, e.g. `source` or `joints_2d`, are for people).
#[derive(Deserialize)]
struct Manifest {
    format: String,
    photos: Vec<ManifestPhoto>,
}

#[derive(Deserialize)]
struct ManifestPhoto {
    file: String,
    dataset: String,
    joints_3d: BTreeMap<String, [f64; 3]>,
    person_box: PersonBox,
}

/// One benchmark photo with its truth.
#[derive(Debug, Clone)]
pub struct RealPhoto {
    /// The photo file.
    pub path: PathBuf,
    /// The manifest's name for it (relative to the folder).
    pub name: String,
    /// Which dataset it comes from (e.g. `h36m`).
    pub dataset: String,
    /// The 12 limb joints, camera frame (x right, y down, z forward), metres.
    pub joints: [[f64; 3]; 12],
    /// The person's box: picks them among those found.
    pub person_box: PersonBox,
}

/// A benchmark folder: `real3d.json` and the photos it names.
#[derive(Debug, Clone)]
pub struct RealSet {
    pub dir: PathBuf,
    pub photos: Vec<RealPhoto>,
}

impl RealSet {
    /// Reads and checks `dir/real3d.json` (docs/evaluation.md); every problem
    /// names the manifest and the photo.
    pub fn load(dir: &Path) -> Result<RealSet, TrainError> {
        let path = dir.join(REAL_MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            TrainError::input(&path, format!("cannot read {}: {e}", path.display()))
        })?;
        let bad = |m: String| TrainError::input(&path, format!("{}: {m}", path.display()));
        let manifest: Manifest = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if manifest.format != REAL_FORMAT {
            return Err(bad(format!(
                "format {:?}, expected {REAL_FORMAT:?}",
                manifest.format
            )));
        }
        if manifest.photos.is_empty() {
            return Err(bad("no photos".into()));
        }
        let mut photos = Vec::with_capacity(manifest.photos.len());
        for p in manifest.photos {
            let rel = Path::new(&p.file);
            if rel.as_os_str().is_empty()
                || rel
                    .components()
                    .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
            {
                return Err(bad(format!(
                    "photo {:?}: must be a path inside the folder",
                    p.file
                )));
            }
            let mut joints = [[0.0; 3]; 12];
            for (k, name) in LIMB_JOINTS.iter().enumerate() {
                let Some(j) = p.joints_3d.get(*name) else {
                    return Err(bad(format!("photo {}: joints_3d has no {name}", p.file)));
                };
                if !j.iter().all(|v| v.is_finite()) || j[2] <= 0.0 {
                    return Err(bad(format!(
                        "photo {}: joints_3d.{name} {j:?} is not a point in front of the camera",
                        p.file
                    )));
                }
                joints[k] = *j;
            }
            let b = p.person_box;
            if !b.is_valid() {
                return Err(bad(format!(
                    "photo {}: person_box {:?} is not a box",
                    p.file,
                    b.to_array()
                )));
            }
            photos.push(RealPhoto {
                path: dir.join(rel),
                name: p.file,
                dataset: p.dataset,
                joints,
                person_box: b,
            });
        }
        Ok(RealSet {
            dir: dir.to_path_buf(),
            photos,
        })
    }
}

/// How `densebody eval --real` runs.
#[derive(Debug, Clone)]
pub struct RealOptions {
    /// The benchmark folder.
    pub dir: PathBuf,
    /// Network weights (None: the default search).
    pub weights: Option<PathBuf>,
    pub pose: PoseModelChoice,
    pub flip_test: bool,
    /// Also reconstruct each photo mirrored and report the disagreement.
    pub mirror: bool,
    /// Only the first N photos.
    pub limit: Option<usize>,
}

/// Root-relative errors of one set of 12 joints against the truth, millimetres.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct JointErrors {
    /// Mean distance after moving the hips' midpoint onto the truth's.
    pub mpjpe_mm: f64,
    /// Mean distance after the best similarity (Procrustes).
    pub pa_mpjpe_mm: f64,
}

/// One photo's figures.
#[derive(Debug, Clone, Serialize)]
pub struct RealRow {
    pub photo: String,
    pub dataset: String,
    /// The fitted body (None: nobody was found in the person's box, or it failed).
    pub fit: Option<JointErrors>,
    /// The pose model's world landmarks of the same person.
    pub world: Option<JointErrors>,
    /// The joint-correspondence floor ([`proportion_floor`]): the true pose on the
    /// fit's skeleton.
    pub floor: Option<JointErrors>,
    /// The true skeleton at one depth: what a body without any depth scores.
    pub flat: JointErrors,
    /// PA-MPJPE between the body of the photo and the mirrored body of the mirrored
    /// photo (0 for a pipeline that treats both alike).
    pub mirror_pa_mm: Option<f64>,
    /// Depth order of the limb bones that point towards or away from the camera
    /// (true change in depth over [`ORDER_MIN_DEPTH_M`]): how many of them each
    /// source orders as the truth does.
    pub depth_order: DepthOrder,
    /// Why `fit` is missing, or the reconstruction's warnings.
    pub notes: Vec<String>,
    /// The joints compared ([`LIMB_JOINTS`] order, metres, root-relative, the
    /// truth's view frame: x right, y down, z away).
    pub joints: RealJoints,
}

/// The 12 joints of one photo as compared (see [`RealRow::joints`]).
#[derive(Debug, Clone, Default, Serialize)]
pub struct RealJoints {
    pub truth: Vec<[f64; 3]>,
    pub fit: Option<Vec<[f64; 3]>>,
    pub world: Option<Vec<[f64; 3]>>,
}

/// Per source: (bones ordered right, bones counted).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DepthOrder {
    pub fit: [usize; 2],
    pub world: [usize; 2],
    /// The landmark model's per-landmark z.
    pub landmark_z: [usize; 2],
}

/// How many of the bones (truth's depth change over [`ORDER_MIN_DEPTH_M`]) `pred`
/// orders in depth as `truth` does.
pub fn depth_order(pred: &[[f64; 3]; 12], truth: &[[f64; 3]; 12]) -> [usize; 2] {
    let mut out = [0, 0];
    for (a, b) in BONES {
        let dz = truth[b][2] - truth[a][2];
        if dz.abs() >= ORDER_MIN_DEPTH_M {
            out[1] += 1;
            if (pred[b][2] - pred[a][2]) * dz > 0.0 {
                out[0] += 1;
            }
        }
    }
    out
}

/// Means over the photos that were reconstructed.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RealMeans {
    pub fit: JointErrors,
    pub world: JointErrors,
    pub floor: JointErrors,
    pub flat: JointErrors,
    /// Mean of the rows' `mirror_pa_mm` (None without --mirror).
    pub mirror_pa_mm: Option<f64>,
    /// The rows' depth orders summed.
    pub depth_order: DepthOrder,
}

/// What `densebody eval --real` reports.
#[derive(Debug, Clone, Serialize)]
pub struct RealReport {
    pub data: String,
    pub weights: String,
    pub photos: usize,
    /// Photos whose person was found and reconstructed (the means are over them).
    pub reconstructed: usize,
    /// Reconstructed photos whose fit beats the flat skeleton in PA-MPJPE.
    pub below_flat: usize,
    pub mean: RealMeans,
    /// The means per dataset.
    pub per_dataset: BTreeMap<String, RealMeans>,
    pub rows: Vec<RealRow>,
}

/// The truth's joints in the view frame of its root's ray, root-relative.
pub fn truth_in_view(joints: &[[f64; 3]; 12]) -> [[f64; 3]; 12] {
    let root = Vector3::from(mid(joints[HIPS[0]], joints[HIPS[1]]));
    let turn =
        Rotation3::rotation_between(&root, &Vector3::z()).unwrap_or_else(Rotation3::identity);
    joints.map(|j| (turn * (Vector3::from(j) - root)).into())
}

/// `points` moved so that their hips' midpoint is the origin.
fn root_relative(points: &[[f64; 3]; 12]) -> [[f64; 3]; 12] {
    let r = mid(points[HIPS[0]], points[HIPS[1]]);
    points.map(|p| [p[0] - r[0], p[1] - r[1], p[2] - r[2]])
}

fn mid(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|k| 0.5 * (a[k] + b[k]))
}

/// Root-relative MPJPE and PA-MPJPE of `pred` against `truth` (both any frame
/// with the same axes; millimetres out, metres in).
pub fn joint_errors(pred: &[[f64; 3]; 12], truth: &[[f64; 3]; 12]) -> JointErrors {
    let as_f32 = |a: &[[f64; 3]; 12]| -> Vec<[f32; 3]> {
        root_relative(a)
            .iter()
            .map(|p| p.map(|v| v as f32))
            .collect()
    };
    let (p, t) = (as_f32(pred), as_f32(truth));
    JointErrors {
        mpjpe_mm: 1e3 * mean_distance(&p, &t),
        pa_mpjpe_mm: 1e3 * mean_distance(&procrustes_align(&p, &t), &t),
    }
}

/// The flat baseline: the truth (view frame) with every joint at the root's depth.
pub fn flat(truth_view: &[[f64; 3]; 12]) -> [[f64; 3]; 12] {
    truth_view.map(|p| [p[0], p[1], 0.0])
}

/// The joint-correspondence floor: the truth's pose (every bone's direction, the
/// hips' and shoulders' lines) on the fit's own skeleton (its bone lengths, hip and
/// shoulder widths, torso length). Our SMPL-style joints sit elsewhere than the
/// mocap markers' joints (the mocap hips are higher and wider), so even a body in
/// the true pose scores this against the truth.
pub fn proportion_floor(truth_view: &[[f64; 3]; 12], fit: &[[f64; 3]; 12]) -> [[f64; 3]; 12] {
    let v = |p: [f64; 3]| Vector3::from(p);
    let (t, f) = (root_relative(truth_view), root_relative(fit));
    let dir = |a: [f64; 3], b: [f64; 3]| {
        (v(b) - v(a))
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::zeros)
    };
    let len = |a: [f64; 3], b: [f64; 3]| (v(b) - v(a)).norm();
    let mut out = [[0.0; 3]; 12];
    // Hips about the root, then the shoulders about their midpoint, placed along
    // the truth's spine at the fit's torso length.
    let half_hips = 0.5 * len(f[HIPS[0]], f[HIPS[1]]);
    let hip_dir = dir(t[HIPS[0]], t[HIPS[1]]);
    out[HIPS[0]] = (-half_hips * hip_dir).into();
    out[HIPS[1]] = (half_hips * hip_dir).into();
    let spine = |p: &[[f64; 3]; 12]| mid(p[0], p[1]);
    let shoulders = v(spine(&t))
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::zeros)
        * v(spine(&f)).norm();
    let half_shoulders = 0.5 * len(f[0], f[1]);
    let shoulder_dir = dir(t[0], t[1]);
    out[0] = (shoulders - half_shoulders * shoulder_dir).into();
    out[1] = (shoulders + half_shoulders * shoulder_dir).into();
    for (a, b) in BONES {
        out[b] = (v(out[a]) + len(f[a], f[b]) * dir(t[a], t[b])).into();
    }
    out
}

/// The 12 limb joints of a fit's SMPL-24 joints (`Outcome::joints_3d`).
fn limb_joints_of(smpl24: &[[f32; 3]]) -> Option<[[f64; 3]; 12]> {
    let mut out = [[0.0; 3]; 12];
    for (k, name) in LIMB_JOINTS.iter().enumerate() {
        let i = SMPL24_NAMES.iter().position(|n| n == name)?;
        out[k] = smpl24.get(i)?.map(f64::from);
    }
    Some(out)
}

/// `joints` of the mirrored photo mirrored back: x negated, left and right swapped.
pub fn unmirror(joints: &[[f64; 3]; 12]) -> [[f64; 3]; 12] {
    std::array::from_fn(|k| {
        let partner = LANDMARK_MIRROR[LIMB_LANDMARKS[k]];
        let j = LIMB_LANDMARKS
            .iter()
            .position(|&l| l == partner)
            .unwrap_or(k);
        [-joints[j][0], joints[j][1], joints[j][2]]
    })
}

/// Runs the benchmark (`progress(done, total)` after each photo).
pub fn evaluate_real(
    opts: &RealOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<RealReport, TrainError> {
    let set = RealSet::load(&opts.dir)?;
    let pipe_opts = PipelineOptions {
        weights: opts.weights.clone(),
        body: None,
        flip_test: opts.flip_test,
        pose: opts.pose.clone(),
    };
    let pipeline = Pipeline::load(&pipe_opts).map_err(|e| pipeline_input(&opts.dir, e))?;
    if !pipeline.has_pose_model() {
        return Err(TrainError::Options(
            "the real-photo benchmark needs the pose model".into(),
        ));
    }
    let weights = match &opts.weights {
        Some(w) => w.display().to_string(),
        None => densebody_pipeline::default_weights()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
    };
    let photos: Vec<&RealPhoto> = set
        .photos
        .iter()
        .take(opts.limit.unwrap_or(usize::MAX))
        .collect();
    let total = photos.len() as u64;
    let mut rows = Vec::with_capacity(photos.len());
    for (k, p) in photos.iter().enumerate() {
        rows.push(evaluate_photo(&pipeline, p, opts.mirror)?);
        progress(k as u64 + 1, total);
    }
    let mut per_dataset = BTreeMap::new();
    for d in rows
        .iter()
        .map(|r| r.dataset.clone())
        .collect::<std::collections::BTreeSet<_>>()
    {
        let subset: Vec<&RealRow> = rows.iter().filter(|r| r.dataset == d).collect();
        per_dataset.insert(d, means(&subset));
    }
    let all: Vec<&RealRow> = rows.iter().collect();
    Ok(RealReport {
        data: set.dir.display().to_string(),
        weights,
        photos: rows.len(),
        reconstructed: rows.iter().filter(|r| r.fit.is_some()).count(),
        below_flat: rows
            .iter()
            .filter(|r| r.fit.is_some_and(|f| f.pa_mpjpe_mm < r.flat.pa_mpjpe_mm))
            .count(),
        mean: means(&all),
        per_dataset,
        rows,
    })
}

/// Means over the rows with a fit (the baselines over the same rows).
fn means(rows: &[&RealRow]) -> RealMeans {
    let done: Vec<&&RealRow> = rows.iter().filter(|r| r.fit.is_some()).collect();
    let avg = |f: &dyn Fn(&RealRow) -> Option<JointErrors>| {
        let v: Vec<JointErrors> = done.iter().filter_map(|r| f(r)).collect();
        let n = v.len().max(1) as f64;
        JointErrors {
            mpjpe_mm: v.iter().map(|e| e.mpjpe_mm).sum::<f64>() / n,
            pa_mpjpe_mm: v.iter().map(|e| e.pa_mpjpe_mm).sum::<f64>() / n,
        }
    };
    let mirrors: Vec<f64> = done.iter().filter_map(|r| r.mirror_pa_mm).collect();
    let mut order = DepthOrder::default();
    for r in &done {
        for (sum, add) in [
            (&mut order.fit, r.depth_order.fit),
            (&mut order.world, r.depth_order.world),
            (&mut order.landmark_z, r.depth_order.landmark_z),
        ] {
            sum[0] += add[0];
            sum[1] += add[1];
        }
    }
    RealMeans {
        depth_order: order,
        fit: avg(&|r| r.fit),
        world: avg(&|r| r.world),
        floor: avg(&|r| r.floor),
        flat: avg(&|r| Some(r.flat)),
        mirror_pa_mm: (!mirrors.is_empty())
            .then(|| mirrors.iter().sum::<f64>() / mirrors.len() as f64),
    }
}

fn evaluate_photo(pipeline: &Pipeline, p: &RealPhoto, mirror: bool) -> Result<RealRow, TrainError> {
    let photo = densebody_photo::load_photo(&p.path, &pipeline.limits)
        .map_err(|e| TrainError::input(&p.path, e))?;
    let truth = truth_in_view(&p.joints);
    let mut row = RealRow {
        photo: p.name.clone(),
        dataset: p.dataset.clone(),
        fit: None,
        world: None,
        floor: None,
        flat: joint_errors(&flat(&truth), &truth),
        mirror_pa_mm: None,
        depth_order: DepthOrder::default(),
        notes: vec![],
        joints: RealJoints {
            truth: truth.to_vec(),
            ..RealJoints::default()
        },
    };
    let outcome = match reconstruct(pipeline, &photo, p.person_box)? {
        Ok(o) => o,
        Err(why) => {
            row.notes.push(why);
            return Ok(row);
        }
    };
    row.notes.clone_from(&outcome.warnings);
    let Some(fit) = limb_joints_of(&outcome.joints_3d) else {
        row.notes
            .push("the body model has no SMPL-24 limb joints".into());
        return Ok(row);
    };
    row.fit = Some(joint_errors(&fit, &truth));
    row.floor = Some(joint_errors(&proportion_floor(&truth, &fit), &truth));
    row.joints.fit = Some(root_relative(&fit).to_vec());
    row.depth_order.fit = depth_order(&fit, &truth);
    if let Some(person) = &outcome.person {
        let world: Option<Vec<[f64; 3]>> = LIMB_LANDMARKS
            .iter()
            .map(|&i| person.world.get(i).map(|w| w.map(f64::from)))
            .collect();
        if let Some(w) = world.and_then(|w| <[[f64; 3]; 12]>::try_from(w).ok()) {
            row.world = Some(joint_errors(&w, &truth));
            row.joints.world = Some(root_relative(&w).to_vec());
            row.depth_order.world = depth_order(&w, &truth);
        }
        let z: Option<Vec<[f64; 3]>> = LIMB_LANDMARKS
            .iter()
            .map(|&i| person.landmarks.get(i).map(|l| [0.0, 0.0, f64::from(l.z)]))
            .collect();
        if let Some(z) = z.and_then(|z| <[[f64; 3]; 12]>::try_from(z).ok()) {
            row.depth_order.landmark_z = depth_order(&z, &truth);
        }
    }
    if mirror {
        let (w, _) = photo.rgb.dimensions();
        let flipped = Photo {
            path: photo.path.clone(),
            rgb: image::imageops::flip_horizontal(&photo.rgb),
            reoriented: photo.reoriented,
        };
        let mirrored_box = p.person_box.mirrored(f64::from(w));
        match reconstruct(pipeline, &flipped, mirrored_box)? {
            Ok(o) => {
                if let Some(m) = limb_joints_of(&o.joints_3d) {
                    row.mirror_pa_mm = Some(joint_errors(&unmirror(&m), &fit).pa_mpjpe_mm);
                }
            }
            Err(why) => row.notes.push(format!("mirrored: {why}")),
        }
    }
    Ok(row)
}

/// `reconstruct`'s path for the person in `person_box`, writing nothing; the inner
/// error is a reason to report (nobody found), the outer one stops the run.
fn reconstruct(
    pipeline: &Pipeline,
    photo: &Photo,
    person_box: PersonBox,
) -> Result<Result<Outcome, String>, TrainError> {
    match pipeline.reconstruct(
        photo,
        &ReconstructOptions::default(),
        PersonChoice::Box(person_box),
        &[],
        None,
    ) {
        Ok(o) => Ok(Ok(o)),
        Err(e @ PipelineError::NoPerson { .. }) => Ok(Err(e.to_string())),
        Err(e) => Err(pipeline_input(&photo.path, e)),
    }
}

fn pipeline_input(path: &Path, e: PipelineError) -> TrainError {
    match e.kind() {
        densebody_pipeline::ErrorKind::Usage => TrainError::Options(e.to_string()),
        _ => TrainError::input(path, e),
    }
}

#[cfg(test)]
mod tests;
