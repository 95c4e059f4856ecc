//! COCO's real 2D poses lifted to 3D poses of the body model's fitting rig, for the
//! pose corpus (docs/poses.md).
//!
//! COCO 2017 labels 17 joints per person in 2D. Each person is fitted with the
//! keypoint-guided fit (2D landmarks only, the shipped pose prior), once per
//! image-shape hypothesis: the labels come normalised by an image size that is not
//! known (most COCO photos are 640 px on the long side, landscape or portrait), and
//! the body's proportions tell the shapes apart where they differ clearly. A fit is kept when it reprojects
//! onto the labels ([`LiftOptions::max_residual_mm`]) and is physically possible
//! (no knee or elbow bent backwards past [`LiftOptions::max_hyperextension_deg`]).
//! The kept poses carry the body's orientation as an upright camera sees it, so
//! people lying, bending or sitting keep that.

use std::path::Path;

use densebody_body::{BodyModel, Pose};
use densebody_fit::{fit_guided, FitModel, GuidedFit, GuidedOptions, Keypoints, LandmarkRegressor};
use nalgebra::{Matrix3, Vector3};

use crate::TrainError;

pub mod corpus;
pub mod sheet;
pub use corpus::{lift_labels, LiftSummary};
pub use sheet::{pose_sheet, write_pose_sheet, SheetOptions};

/// Joints per COCO person.
pub const COCO_JOINTS: usize = 17;

/// The BlazePose landmark (the fit's landmark order) of each COCO joint: nose,
/// eyes, ears, shoulders, elbows, wrists, hips, knees, ankles (left before right).
pub const COCO_TO_LANDMARK: [usize; COCO_JOINTS] = [
    0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28,
];

/// COCO's shoulders and hips (indices into the 17 joints): a lift needs all four,
/// since they give the body's orientation.
pub const COCO_TORSO: [usize; 4] = [5, 6, 11, 12];

/// One labelled person: joints normalised by the image's width (x) and height (y).
#[derive(Debug, Clone, PartialEq)]
pub struct CocoPerson {
    pub points: [[f32; 2]; COCO_JOINTS],
    /// Whether the joint is labelled (COCO visibility 1 "labelled, hidden" or 2
    /// "visible"; 0 has no position).
    pub labelled: [bool; COCO_JOINTS],
}

impl CocoPerson {
    /// Labelled joints.
    pub fn num_labelled(&self) -> usize {
        self.labelled.iter().filter(|&&l| l).count()
    }
}

/// Parses a YOLO-pose label file: one person per line, `class cx cy w h` and then
/// 17 times `x y v`, all normalised by the image size. Blank lines are skipped;
/// anything else that is not such a line is an error naming the file and line.
pub fn parse_labels(text: &str, path: &Path) -> Result<Vec<CocoPerson>, TrainError> {
    let mut people = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |problem: String| {
            TrainError::input(path, format!("{}:{}: {problem}", path.display(), n + 1))
        };
        let v: Vec<f32> = line
            .split_whitespace()
            .map(|t| {
                t.parse::<f32>()
                    .map_err(|_| bad(format!("'{t}' is not a number")))
            })
            .collect::<Result<_, _>>()?;
        if v.len() != 5 + 3 * COCO_JOINTS {
            return Err(bad(format!(
                "{} values, a person has {} (class, box, 17 x (x y v))",
                v.len(),
                5 + 3 * COCO_JOINTS
            )));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(bad("a value is not finite".into()));
        }
        if v[0] != 0.0 {
            return Err(bad(format!(
                "class {} (only 0, person, has keypoints)",
                v[0]
            )));
        }
        let mut p = CocoPerson {
            points: [[0.0; 2]; COCO_JOINTS],
            labelled: [false; COCO_JOINTS],
        };
        for j in 0..COCO_JOINTS {
            let (x, y, vis) = (v[5 + 3 * j], v[6 + 3 * j], v[7 + 3 * j]);
            if ![0.0, 1.0, 2.0].contains(&vis) {
                return Err(bad(format!("joint {j}: visibility {vis} (0, 1 or 2)")));
            }
            // Labels may sit a hair outside the image (rounding); further is wrong.
            if vis > 0.0 && !((-0.01..=1.01).contains(&x) && (-0.01..=1.01).contains(&y)) {
                return Err(bad(format!(
                    "joint {j}: ({x}, {y}) is outside the image (normalised 0-1)"
                )));
            }
            p.points[j] = [x, y];
            p.labelled[j] = vis > 0.0;
        }
        people.push(p);
    }
    Ok(people)
}

/// How people are lifted and which lifts are kept.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LiftOptions {
    /// Labelled joints a person needs (of 17), the four torso joints among them.
    pub min_labelled: usize,
    /// Image shapes (width / height) tried per photo, the presumed one first.
    pub aspects: Vec<f32>,
    /// Another shape replaces the first only where its fit reprojects better by
    /// more than this, millimetres: COCO's labels reproject better on a narrower
    /// photo whatever its true shape (median 1.5 mm better at 3:4 than at 4:3 over
    /// 296 photos), while a wrong shape costs 3 to 20 mm on exact labels.
    pub aspect_margin_mm: f32,
    /// Largest mean distance of the fitted landmarks from the labels, in the fitted
    /// body's millimetres.
    pub max_residual_mm: f32,
    /// Largest backward bend of a knee or elbow, degrees.
    pub max_hyperextension_deg: f32,
}

impl Default for LiftOptions {
    fn default() -> Self {
        LiftOptions {
            min_labelled: 12,
            // 640 x 480 and 480 x 640, COCO's commonest shapes; 640 x 427 and 427 x 640
            // differ from them by 12 % and fit alike.
            aspects: vec![4.0 / 3.0, 3.0 / 4.0],
            aspect_margin_mm: 3.0,
            max_residual_mm: 30.0,
            max_hyperextension_deg: 15.0,
        }
    }
}

impl LiftOptions {
    /// Checks the options.
    pub fn validate(&self) -> Result<(), TrainError> {
        if self.aspects.is_empty() || self.aspects.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
            return Err(TrainError::Options(format!(
                "aspects must be positive numbers, got {:?}",
                self.aspects
            )));
        }
        if !(4..=COCO_JOINTS).contains(&self.min_labelled) {
            return Err(TrainError::Options(format!(
                "min_labelled must be 4 to {COCO_JOINTS}, got {}",
                self.min_labelled
            )));
        }
        for (n, v) in [
            ("max_residual_mm", self.max_residual_mm),
            ("max_hyperextension_deg", self.max_hyperextension_deg),
            ("aspect_margin_mm", self.aspect_margin_mm),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TrainError::Options(format!("{n} must be >= 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// Why a person gave no pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reject {
    /// Fewer labelled joints than [`LiftOptions::min_labelled`].
    FewJoints,
    /// A shoulder or hip unlabelled.
    NoTorso,
    /// The fit failed.
    FitFailed,
    /// The fit does not reproject onto the labels.
    Reprojection,
    /// A knee or elbow bent backwards.
    Hyperextended,
}

impl Reject {
    pub const ALL: [Reject; 5] = [
        Reject::FewJoints,
        Reject::NoTorso,
        Reject::FitFailed,
        Reject::Reprojection,
        Reject::Hyperextended,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Reject::FewJoints => "few_joints",
            Reject::NoTorso => "no_torso",
            Reject::FitFailed => "fit_failed",
            Reject::Reprojection => "reprojection",
            Reject::Hyperextended => "hyperextended",
        }
    }
}

/// A kept lift.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LiftedPose {
    /// Fitting-rig rotations (axis-angle, parent frame); the root's is the body's
    /// orientation in an upright camera's frame turned to the model's axes (Y up,
    /// the camera looking along -Z).
    pub rotations: Vec<[f32; 3]>,
    /// Mean landmark reprojection distance, the body's millimetres.
    pub residual_mm: f32,
    /// The image shape (width / height) the photo's fits chose.
    pub aspect: f32,
}

/// The limb joints of the fitting rig that the plausibility test reads.
#[derive(Debug, Clone)]
struct Limbs {
    /// (upper joint, middle joint, end joint, bend towards the front?) per limb.
    chains: Vec<(usize, usize, usize, bool)>,
    /// Per chain, the rest-pose bending axis in the middle joint's parent frame.
    axes: Vec<Vector3<f32>>,
}

impl Limbs {
    fn new(model: &BodyModel, rig: usize) -> Result<Limbs, TrainError> {
        let r = model.rigs.get(rig).ok_or_else(|| {
            TrainError::Options(format!("the body model has no rig {rig} (fitting rig)"))
        })?;
        let find = |n: &str| {
            r.joint_names.iter().position(|j| j == n).ok_or_else(|| {
                TrainError::Options(format!("the fitting rig '{}' has no joint '{n}'", r.name))
            })
        };
        let rest = model.rest_joints(rig, &vec![0.0; model.num_shapes])?;
        let mut chains = Vec::new();
        let mut axes = Vec::new();
        for side in ["L", "R"] {
            // Knees bend the shin backwards, elbows the forearm forwards.
            for (a, b, c, front) in [
                ("upperleg01", "lowerleg01", "foot", false),
                ("upperarm01", "lowerarm01", "wrist", true),
            ] {
                let (a, b, c) = (
                    find(&format!("{a}.{side}"))?,
                    find(&format!("{b}.{side}"))?,
                    find(&format!("{c}.{side}"))?,
                );
                let d = (Vector3::from(rest[c]) - Vector3::from(rest[b])).normalize();
                let towards = if front { Vector3::z() } else { -Vector3::z() };
                // Turning d about d x towards moves it towards `towards`.
                let axis = d.cross(&towards);
                if axis.norm() < 1e-3 {
                    return Err(TrainError::Options(format!(
                        "rig '{}': the {} bone points along the body's front axis at rest",
                        r.name, r.joint_names[b]
                    )));
                }
                chains.push((a, b, c, front));
                axes.push(axis.normalize());
            }
        }
        Ok(Limbs { chains, axes })
    }

    /// The largest backward bend of a knee or elbow, degrees (0 when all bend the
    /// natural way or are straight).
    fn worst_hyperextension_deg(
        &self,
        model: &BodyModel,
        rig: usize,
        pose: &Pose,
    ) -> Result<f32, TrainError> {
        let posed = model.pose(rig, &vec![0.0; model.num_shapes], pose)?;
        let mut worst = 0.0f32;
        for (&(a, b, c, _), axis) in self.chains.iter().zip(&self.axes) {
            let p = |j: usize| Vector3::from(posed.joints[j]);
            let (upper, lower) = ((p(b) - p(a)).normalize(), (p(c) - p(b)).normalize());
            // The bending axis turns with the limb's upper bone (the middle joint's
            // parent frame).
            let parent = model.rigs[rig].parents[b].unwrap_or(0);
            let rot: Matrix3<f32> = posed.world[parent].fixed_view::<3, 3>(0, 0).into_owned();
            let bend = upper.cross(&lower).dot(&(rot * axis));
            if bend < 0.0 {
                worst = worst.max((-bend).clamp(0.0, 1.0).asin().to_degrees());
            }
        }
        Ok(worst)
    }
}

/// Lifts people with one fitting model, regressor and fit options.
pub struct Lifter<'a> {
    model: &'a BodyModel,
    fm: &'a FitModel<'a>,
    reg: &'a LandmarkRegressor,
    fit: GuidedOptions,
    opts: LiftOptions,
    limbs: Limbs,
}

/// The flip between the crop frame (x right, y down, the camera looking along +z)
/// and the model's axes (Y up, facing +Z).
fn crop_flip() -> Matrix3<f32> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
}

impl<'a> Lifter<'a> {
    /// `fm` must be built from `model`. `fit`: the guided fit's options (e.g. the pipeline's, with the pose prior).
    pub fn new(
        model: &'a BodyModel,
        fm: &'a FitModel<'a>,
        reg: &'a LandmarkRegressor,
        fit: GuidedOptions,
        opts: LiftOptions,
    ) -> Result<Lifter<'a>, TrainError> {
        opts.validate()?;
        fit.validate()?;
        let limbs = Limbs::new(model, model.fit_rig)?;
        Ok(Lifter {
            model,
            fm,
            reg,
            fit,
            opts,
            limbs,
        })
    }

    pub fn options(&self) -> &LiftOptions {
        &self.opts
    }

    /// The pose prior's weight in the fit. With [`Lifter::prior_source`] it is what
    /// the lifts depend on besides the options: parts and the manifest record both,
    /// so lifts made with another prior are never mixed.
    pub fn prior_weight(&self) -> f32 {
        self.fit.prior_weight
    }

    /// The pose prior's own description (what it was learned from), or "none".
    pub fn prior_source(&self) -> String {
        self.fit
            .pose_prior
            .as_ref()
            .map_or_else(|| "none".to_string(), |p| p.source().to_string())
    }

    /// Whether `p` has the joints a lift needs.
    pub fn usable(&self, p: &CocoPerson) -> Result<(), Reject> {
        if p.num_labelled() < self.opts.min_labelled {
            return Err(Reject::FewJoints);
        }
        if COCO_TORSO.iter().any(|&j| !p.labelled[j]) {
            return Err(Reject::NoTorso);
        }
        Ok(())
    }

    /// The fit's keypoints of `p` in a photo of shape `aspect` (width / height): the
    /// labels in the map frame of the square around them.
    pub fn keypoints(p: &CocoPerson, aspect: f32) -> Keypoints {
        let px: Vec<[f32; 2]> = p.points.iter().map(|q| [q[0] * aspect, q[1]]).collect();
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        for (q, _) in px.iter().zip(&p.labelled).filter(|(_, &l)| l) {
            for a in 0..2 {
                lo[a] = lo[a].min(q[a]);
                hi[a] = hi[a].max(q[a]);
            }
        }
        let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
        let half = ((hi[0] - lo[0]).max(hi[1] - lo[1]) / 2.0).max(1e-6) * 1.15;
        let n = densebody_fit::NUM_LANDMARKS;
        let mut points_2d = vec![[0.0f32; 2]; n];
        let mut confidence = vec![0.0f32; n];
        for j in 0..COCO_JOINTS {
            if p.labelled[j] {
                let l = COCO_TO_LANDMARK[j];
                points_2d[l] = [(px[j][0] - centre[0]) / half, (px[j][1] - centre[1]) / half];
                confidence[l] = 1.0;
            }
        }
        Keypoints {
            points_2d,
            confidence,
            world: None,
            world_gain: None,
        }
    }

    fn fit_one(&self, p: &CocoPerson, aspect: f32) -> Option<GuidedFit> {
        fit_guided(
            self.fm,
            self.reg,
            None,
            &Self::keypoints(p, aspect),
            &self.fit,
        )
        .ok()
    }

    /// The kept pose of a fit, or why it is not kept.
    fn judge(&self, f: &GuidedFit, aspect: f32) -> Result<LiftedPose, Reject> {
        if !(f.fit.residual_mm.is_finite() && f.fit.residual_mm <= self.opts.max_residual_mm) {
            return Err(Reject::Reprojection);
        }
        let mut rotations = f.fit.theta.clone();
        let r = Matrix3::from_fn(|i, j| f.fit.rotation[i][j]);
        let root = densebody_body::rotation::axis_angle_to_matrix(rotations[0]);
        rotations[0] = densebody_body::rotation::matrix_to_axis_angle(&(crop_flip() * r * root));
        let pose = Pose {
            rotations,
            translation: [0.0; 3],
        };
        let rig = self.model.fit_rig;
        match self.limbs.worst_hyperextension_deg(self.model, rig, &pose) {
            Ok(d) if d <= self.opts.max_hyperextension_deg => Ok(LiftedPose {
                rotations: pose.rotations,
                residual_mm: f.fit.residual_mm,
                aspect,
            }),
            Ok(_) => Err(Reject::Hyperextended),
            Err(_) => Err(Reject::FitFailed),
        }
    }

    /// Lifts the people of one photo. The image shape is chosen on the person with
    /// the most labelled joints (its fit's reprojection over the shapes tried, see
    /// [`LiftOptions::aspect_margin_mm`]), and
    /// everyone in the photo is then fitted at that shape. One result per person,
    /// in order.
    pub fn lift_photo(&self, people: &[CocoPerson]) -> Vec<Result<LiftedPose, Reject>> {
        let usable: Vec<Result<(), Reject>> = people.iter().map(|p| self.usable(p)).collect();
        let lead = (0..people.len())
            .filter(|&i| usable[i].is_ok())
            .max_by_key(|&i| people[i].num_labelled());
        let Some(lead) = lead else {
            return usable
                .into_iter()
                .map(|u| Err(u.err().unwrap_or(Reject::FewJoints)))
                .collect();
        };
        let mut best: Option<(f32, GuidedFit)> = None;
        for (i, &a) in self.opts.aspects.iter().enumerate() {
            let margin = if i == 0 {
                0.0
            } else {
                self.opts.aspect_margin_mm
            };
            if let Some(f) = self.fit_one(&people[lead], a) {
                if best
                    .as_ref()
                    .is_none_or(|(_, b)| f.fit.residual_mm < b.fit.residual_mm - margin)
                {
                    best = Some((a, f));
                }
            }
        }
        let Some((aspect, lead_fit)) = best else {
            return usable
                .into_iter()
                .map(|u| Err(u.err().unwrap_or(Reject::FitFailed)))
                .collect();
        };
        let mut lead_fit = Some(lead_fit);
        (0..people.len())
            .map(|i| {
                usable[i]?;
                let f = if i == lead {
                    lead_fit.take()
                } else {
                    self.fit_one(&people[i], aspect)
                };
                match f {
                    Some(f) => self.judge(&f, aspect),
                    None => Err(Reject::FitFailed),
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests;
