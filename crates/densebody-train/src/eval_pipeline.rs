//! The whole pipeline inside `densebody eval` (docs/evaluation.md): on each test
//! render the pose model finds the people, the largest is taken, the crop comes from
//! that person's box exactly as `reconstruct` frames it (the pipeline's own
//! `people::body_box`, `PersonBox::crop` with `framing::DEFAULT_MARGIN`,
//! `densebody_photo::crop_resize`), and the network runs on that crop through the
//! pipeline's predictor (`Pipeline::predict`, flip-averaged). The predicted map is
//! then in the *detected* crop's frame, so it leaves it through a [`CropFrame`]
//! of the sample's intrinsics, the detected crop box (sample pixels) and the
//! sample's root depth ([`detected_frame`]).
//!
//! Also here: the 2D metric (PCK of projected joints, [`PckSum`]). The guided fit's
//! inputs (keypoints, dense confidences) come from the pipeline's own
//! [`densebody_pipeline::guided_evidence`]; the diagnostic [`EvidenceOracle`]
//! swaps parts of them for the truth.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use densebody_body::BodyModel;
use densebody_fit::{Keypoints, LandmarkRegressor};
use densebody_net::DenseBodyNet;
use densebody_photo::{CropBox, Photo};
use densebody_pipeline::{
    crowd, framing, people, GuidedEvidence, NetPredictor, PersonBox, PersonChoice, Pipeline,
    PipelineError, PoseModelChoice, Predictor,
};
use densebody_synth::{sample_crop_frame, Sample};
use densebody_uvmap::CropFrame;
use image::RgbImage;

use crate::TrainError;

/// PCK thresholds, as fractions of the body height (the larger side of the
/// ground-truth projected body's box).
pub const PCK_ALPHAS: [f64; 2] = [0.05, 0.1];

/// Diagnostic: ground truth in place of the pose model's evidence in the guided
/// fit, to measure what each part of the evidence costs (docs/evaluation.md).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EvidenceOracle {
    /// The 2D landmarks are the landmark regressor on the true vertices, projected
    /// (all seen, confidence 1).
    pub landmarks_2d: bool,
    /// The world landmarks are the regressor on the true camera-frame vertices,
    /// hip-centred.
    pub world: bool,
    /// No dense term (landmarks and priors only).
    pub no_dense: bool,
}

impl EvidenceOracle {
    /// Whether any evidence is replaced or left out.
    pub fn any(&self) -> bool {
        self.landmarks_2d || self.world || self.no_dense
    }

    /// `kp` with the parts this oracle names replaced by the truth (`truth_cam`: the
    /// true vertices, camera frame; `frame`: the crop's); `kp` itself, not a copy,
    /// when it names none of them.
    pub fn apply<'k>(
        &self,
        kp: &'k Keypoints,
        regressor: &LandmarkRegressor,
        frame: &CropFrame,
        truth_cam: &[[f32; 3]],
    ) -> Result<Cow<'k, Keypoints>, TrainError> {
        if !(self.landmarks_2d || self.world) {
            return Ok(Cow::Borrowed(kp));
        }
        let mut kp = kp.clone();
        if self.landmarks_2d {
            let lm = regressor.apply(&frame.points_to_map(truth_cam)?);
            kp.points_2d = lm.iter().map(|p| [p[0], p[1]]).collect();
            kp.confidence = vec![1.0; lm.len()];
        }
        if self.world {
            let lm = regressor.apply(truth_cam);
            let hip = [0, 1, 2].map(|k| 0.5 * (lm[23][k] + lm[24][k]));
            kp.world = Some(
                lm.iter()
                    .map(|p| [0, 1, 2].map(|k| p[k] - hip[k]))
                    .collect(),
            );
        }
        Ok(Cow::Owned(kp))
    }
}

/// Diagnostic: part of every test render taken away before the pose model and
/// the network see it, to measure what the pipeline makes of limbs out of view
/// against the truth (the metrics still cover the whole body).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Occlusion {
    /// The rows from this fraction of the height down painted flat (a desk).
    Cover(f64),
    /// The render cut off at this fraction of its height (a frame's edge).
    Cut(f64),
}

impl Occlusion {
    /// Parses `cover:F` or `cut:F`, F in [0.2, 1).
    pub fn parse(spec: &str) -> Result<Occlusion, String> {
        let (kind, f) = spec
            .split_once(':')
            .ok_or_else(|| format!("{spec}: expected cover:F or cut:F"))?;
        let f: f64 = f
            .parse()
            .map_err(|_| format!("{spec}: {f} is not a number"))?;
        if !(0.2..1.0).contains(&f) {
            return Err(format!("{spec}: the fraction must be in [0.2, 1)"));
        }
        match kind {
            "cover" => Ok(Occlusion::Cover(f)),
            "cut" => Ok(Occlusion::Cut(f)),
            _ => Err(format!("{spec}: expected cover:F or cut:F")),
        }
    }

    /// `rgb` with this occlusion applied (row coordinates unchanged).
    pub fn apply(&self, mut rgb: RgbImage) -> RgbImage {
        let (w, h) = rgb.dimensions();
        let row = |f: f64| ((f * f64::from(h)).round() as u32).clamp(1, h);
        match *self {
            Occlusion::Cover(f) => {
                for y in row(f)..h {
                    for x in 0..w {
                        rgb.put_pixel(x, y, image::Rgb(COVER_RGB));
                    }
                }
                rgb
            }
            Occlusion::Cut(f) => image::imageops::crop_imm(&rgb, 0, 0, w, row(f)).to_image(),
        }
    }
}

/// The cover's colour: a plain brown, like a desk.
const COVER_RGB: [u8; 3] = [120, 80, 40];

/// What the pose model and the network made of one test render.
pub struct Detected {
    /// The network crop around the chosen person, sample pixels.
    pub crop: CropBox,
    /// The network's map of that crop (flip-averaged as the pipeline does).
    pub map: Vec<f32>,
    /// The guided fit's inputs, as `reconstruct` makes them
    /// (`Pipeline::guided_evidence`).
    pub guided: GuidedEvidence,
    /// How many people were found.
    pub people: usize,
    /// Seconds spent in the pose model and in the network.
    pub pose_s: f64,
    pub network_s: f64,
}

/// The pipeline with its pose model, loaded once.
pub struct PoseStage {
    pipeline: Pipeline,
    occlusion: Option<Occlusion>,
}

impl PoseStage {
    /// The pipeline around the network of `weights` (exported weights: the
    /// pipeline's own [`NetPredictor`]; a training checkpoint: `net`, already
    /// loaded, behind the same flip averaging) and the pose model `pose`.
    pub fn load(
        model: &BodyModel,
        weights: &Path,
        checkpoint_net: Option<&DenseBodyNet>,
        flip_test: bool,
        pose: &PoseModelChoice,
        occlusion: Option<Occlusion>,
    ) -> Result<PoseStage, TrainError> {
        let pipe_err = |e: PipelineError| pipeline_error(weights, e);
        let predictor: Box<dyn Predictor> = match checkpoint_net {
            Some(net) => {
                Box::new(NetPredictor::from_net(net, weights, flip_test).map_err(pipe_err)?)
            }
            None => Box::new(NetPredictor::open(weights, flip_test).map_err(pipe_err)?),
        };
        let pose_model = densebody_pipeline::load_pose(pose)
            .map_err(|e| pipeline_error(&pose_dir(pose).unwrap_or_default(), e))?;
        if pose_model.is_none() {
            return Err(TrainError::Options(
                "the whole-pipeline evaluation needs the pose model".into(),
            ));
        }
        let pipeline = Pipeline::new(model.clone(), predictor)
            .map_err(pipe_err)?
            .with_pose(pose_model);
        Ok(PoseStage {
            pipeline,
            occlusion,
        })
    }

    /// The network's input side.
    pub fn resolution(&self) -> u32 {
        self.pipeline.resolution()
    }

    /// Finds the largest person on sample `s`'s render (named `name` in messages)
    /// and predicts the map of the crop around them; None when nobody is found
    /// (the seconds the pose model took then come with it).
    pub fn run(&self, s: &Sample, name: &Path) -> Result<Result<Detected, f64>, TrainError> {
        let index = s.meta.index;
        let rgb = sample_rgb(s)?;
        let rgb = match self.occlusion {
            Some(o) => o.apply(rgb),
            None => rgb,
        };
        let photo = Photo {
            path: name.to_path_buf(),
            rgb,
            reoriented: false,
        };
        let fail = |e: PipelineError| TrainError::Sample {
            index,
            problem: e.to_string(),
        };
        let t0 = Instant::now();
        let found = self
            .pipeline
            .people(&photo)
            .map_err(fail)?
            .unwrap_or_default();
        let pose_s = t0.elapsed().as_secs_f64();
        let boxes: Vec<PersonBox> = found.iter().map(|(_, b)| *b).collect();
        let Some(chosen) = people::choose(&boxes, PersonChoice::Largest) else {
            return Ok(Err(pose_s));
        };
        let (person, body_box) = &found[chosen];
        // As `Pipeline::reconstruct_person` frames a detected person.
        let (w, h) = photo.rgb.dimensions();
        let crowd::LandmarkViews {
            seen,
            in_view,
            crowded,
        } = crowd::landmark_views(&found, chosen, w, h);
        let crop = body_box.crop(framing::DEFAULT_MARGIN);
        let crop_rgb = densebody_photo::crop_resize(&photo.rgb, &crop, self.resolution());
        let t1 = Instant::now();
        let evidence = self
            .pipeline
            .evidence_for(person, &seen, &crop)
            .map_err(fail)?;
        let map = self
            .pipeline
            .predict(&crop_rgb, evidence.as_ref())
            .map_err(fail)?;
        let network_s = t1.elapsed().as_secs_f64();
        let mut guided =
            self.pipeline
                .guided_evidence(&person.landmarks, &seen, &in_view, &person.world, &crop);
        crowd::hide_crowded(&mut guided.keypoints, &crowded);
        Ok(Ok(Detected {
            crop,
            map,
            guided,
            people: found.len(),
            pose_s,
            network_s,
        }))
    }
}

/// The pose model's folder that `pose` names (None when it is off or not found).
pub fn pose_dir(pose: &PoseModelChoice) -> Option<PathBuf> {
    match pose {
        PoseModelChoice::Off => None,
        PoseModelChoice::Dir(d) => Some(d.clone()),
        PoseModelChoice::Default => densebody_pipeline::assets::find_pose_models()
            .ok()
            .and_then(|(det, _)| det.parent().map(Path::to_path_buf)),
    }
}

/// A pipeline error as a train error: bad input files stay bad input (naming
/// `path`), the rest says what failed.
fn pipeline_error(path: &Path, e: PipelineError) -> TrainError {
    match e.kind() {
        densebody_pipeline::ErrorKind::Usage => TrainError::Options(e.to_string()),
        _ => TrainError::input(path, e),
    }
}

/// The render of sample `s` as an image.
pub fn sample_rgb(s: &Sample) -> Result<RgbImage, TrainError> {
    let side = u32::try_from(s.resolution).map_err(|_| TrainError::Sample {
        index: s.meta.index,
        problem: "image size out of range".into(),
    })?;
    RgbImage::from_raw(side, side, s.image.clone()).ok_or_else(|| TrainError::Sample {
        index: s.meta.index,
        problem: "the image has the wrong size".into(),
    })
}

/// The crop frame of a map predicted for `crop` (sample pixels) of sample `s`: the
/// sample's intrinsics and root depth, the detected crop box. With the sample's own
/// crop (its whole image) it is `sample_crop_frame`.
pub fn detected_frame(s: &Sample, crop: CropBox) -> Result<CropFrame, TrainError> {
    let cam = &s.meta.camera;
    if cam.width != s.resolution || cam.height != s.resolution {
        return Err(TrainError::Sample {
            index: s.meta.index,
            problem: format!(
                "camera of {}x{} pixels, image of {}^2: the detected crop has no frame",
                cam.width, cam.height, s.resolution
            ),
        });
    }
    let own = sample_crop_frame(cam, s.meta.root_depth)?;
    Ok(CropFrame::new(own.intrinsics, crop, own.root_depth)?)
}

/// Camera-frame points projected into the sample's image (pixels).
pub fn project(s: &Sample, points: &[[f32; 3]]) -> Vec<[f32; 2]> {
    points.iter().map(|&p| s.meta.camera.project(p)).collect()
}

/// The larger side of the points' bounding box (0 without finite points).
pub fn box_side(points: &[[f32; 2]]) -> f64 {
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for p in points
        .iter()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
    {
        for a in 0..2 {
            lo[a] = lo[a].min(f64::from(p[a]));
            hi[a] = hi[a].max(f64::from(p[a]));
        }
    }
    if lo[0] > hi[0] {
        return 0.0;
    }
    (hi[0] - lo[0]).max(hi[1] - lo[1])
}

/// Running PCK of one stage: joints within `alpha * h` of the truth, per threshold.
/// Joints of samples the stage has no prediction for count as misses.
#[derive(Debug, Clone, Copy, Default)]
pub struct PckSum {
    hits: [u64; 2],
    /// Joints of the samples with a detection.
    detected_joints: u64,
}

impl PckSum {
    /// Adds a detected sample: `pred` (None: the stage failed on it, all misses)
    /// against `truth` with body height `h` pixels; returns its hits per threshold.
    pub fn add(&mut self, pred: Option<&[[f32; 2]]>, truth: &[[f32; 2]], h: f64) -> [u64; 2] {
        self.detected_joints += truth.len() as u64;
        let mut hits = [0u64; 2];
        for (p, t) in pred.unwrap_or_default().iter().zip(truth) {
            let d = f64::from(p[0] - t[0]).hypot(f64::from(p[1] - t[1]));
            for (hit, alpha) in hits.iter_mut().zip(PCK_ALPHAS) {
                // NaN distances are misses.
                if d < alpha * h {
                    *hit += 1;
                }
            }
        }
        for (sum, hit) in self.hits.iter_mut().zip(hits) {
            *sum += hit;
        }
        hits
    }

    /// (over all samples' `all_joints`, over the detected samples' joints), per
    /// threshold.
    pub fn rates(&self, all_joints: u64) -> [(f64, f64); 2] {
        let rate = |h: u64, n: u64| if n == 0 { 0.0 } else { h as f64 / n as f64 };
        self.hits
            .map(|h| (rate(h, all_joints), rate(h, self.detected_joints)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{ground_truth, map_vertices, mean_distance, translate};
    use densebody_synth::{PoseSources, Split, SynthConfig, Synthesizer};
    use std::sync::Arc;

    fn sample(model: &Arc<BodyModel>) -> Sample {
        let poses = PoseSources::procedural_only(model).expect("poses");
        let cfg = SynthConfig {
            resolution: 64,
            map_resolution: 64,
            ..SynthConfig::default()
        };
        let synth = Synthesizer::new(model.clone(), cfg, poses).expect("synthesizer");
        synth.generate(5, Split::Test, 3).expect("sample")
    }

    /// The ground-truth map re-expressed in another crop (shifted, scaled, partly
    /// outside the image) and read back through that crop's frame gives the same
    /// camera-frame vertices as the sample's own map through its own frame.
    #[test]
    fn map_in_a_shifted_and_scaled_crop_reads_back_to_the_truth() {
        let model = Arc::new(densebody_body::default_model().expect("model"));
        let s = sample(&model);
        let mapper =
            densebody_uvmap::UvMapper::for_model(&model, s.map_resolution).expect("mapper");
        let own = map_vertices(&mapper, &s.map, &s).expect("own frame");
        let (gt_v, gt_j) = ground_truth(&model, &s).expect("truth");
        // The re-posed truth lacks the (unstored) root translation: put it back.
        let truth = translate(&gt_v, gt_j[0], s.meta.joints_3d[0]);
        let floor = mean_distance(&own, &truth) * 1000.0;
        let side = s.resolution as f64;
        for crop in [
            CropBox {
                x: 7.0,
                y: -5.0,
                w: 0.8 * side,
                h: 0.8 * side,
            },
            CropBox {
                x: -12.5,
                y: 3.0,
                w: 1.3 * side,
                h: 1.3 * side,
            },
        ] {
            let frame = detected_frame(&s, crop).expect("frame");
            let values = frame.points_to_map(&truth).expect("to map");
            let map = mapper.render(&values).expect("render");
            let back = frame.points_from_map(&mapper.resample(&map).expect("resample"));
            let err = mean_distance(&back, &truth) * 1000.0;
            let vs_own = mean_distance(&back, &own) * 1000.0;
            // Read through the sample's own frame instead, the map is far off.
            let wrong = map_vertices(&mapper, &map, &s).expect("own frame");
            let wrong = mean_distance(&wrong, &truth) * 1000.0;
            eprintln!(
                "crop {crop:?}: {err:.2} mm from the truth (own crop {floor:.2} mm), {vs_own:.3} mm from the own crop's reading; {wrong:.0} mm through the wrong frame"
            );
            assert!(vs_own < 0.1, "crop {crop:?}: {vs_own} mm");
            assert!(err < floor + 0.1, "crop {crop:?}: {err} mm vs {floor} mm");
            assert!(wrong > 50.0, "{wrong} mm");
        }
        // With the sample's own crop the frame is the sample's.
        let whole = CropBox {
            x: 0.0,
            y: 0.0,
            w: side,
            h: side,
        };
        let frame = detected_frame(&s, whole).expect("frame");
        assert_eq!(
            frame,
            sample_crop_frame(&s.meta.camera, s.meta.root_depth).expect("own")
        );
    }

    #[test]
    fn occlusions_parse_and_take_the_lower_part_away() {
        assert_eq!(Occlusion::parse("cover:0.55"), Ok(Occlusion::Cover(0.55)));
        assert_eq!(Occlusion::parse("cut:0.5"), Ok(Occlusion::Cut(0.5)));
        for bad in ["cover", "cover:x", "cut:0.1", "cut:1", "hide:0.5", ""] {
            assert!(Occlusion::parse(bad).is_err(), "{bad}");
        }
        let img = RgbImage::from_pixel(10, 20, image::Rgb([1, 2, 3]));
        let covered = Occlusion::Cover(0.5).apply(img.clone());
        assert_eq!(covered.dimensions(), (10, 20));
        assert_eq!(covered.get_pixel(4, 9).0, [1, 2, 3]);
        assert_eq!(covered.get_pixel(4, 10).0, COVER_RGB);
        assert_eq!(covered.get_pixel(9, 19).0, COVER_RGB);
        let cut = Occlusion::Cut(0.55).apply(img);
        assert_eq!(cut.dimensions(), (10, 11));
    }

    #[test]
    fn pck_counts_hits_misses_and_failures() {
        let truth = [[0.0f32, 0.0], [10.0, 0.0], [0.0, 10.0], [5.0, 5.0]];
        // h = 100: thresholds 5 and 10 pixels.
        let pred = [[1.0f32, 0.0], [16.0, 0.0], [0.0, 30.0], [f32::NAN, 5.0]];
        let mut p = PckSum::default();
        assert_eq!(p.add(Some(&pred), &truth, 100.0), [1, 2]);
        let [a, b] = p.rates(8);
        assert_eq!(a, (1.0 / 8.0, 1.0 / 4.0));
        assert_eq!(b, (2.0 / 8.0, 2.0 / 4.0));
        // A failed stage on a detected sample: four more misses over detected.
        assert_eq!(p.add(None, &truth, 100.0), [0, 0]);
        assert_eq!(p.rates(8)[1], (2.0 / 8.0, 2.0 / 8.0));
        assert_eq!(PckSum::default().rates(0), [(0.0, 0.0); 2]);
        assert_eq!(box_side(&[[1.0, 2.0], [4.0, 9.0], [f32::NAN, 100.0]]), 7.0);
        assert_eq!(box_side(&[]), 0.0);
    }
}
