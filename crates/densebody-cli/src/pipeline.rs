//! The photo-to-avatar pipeline shared by `densebody reconstruct` and `batch`:
//! photo -> framing + crop -> network map -> re-sampled vertices -> body fit ->
//! export. [`Pipeline`] holds what is loaded once (network, body model, UV tables)
//! and is shared by the batch's worker threads.

use std::path::{Path, PathBuf};

use anyhow::Context;
use densebody_body::BodyModel;
use image::RgbImage;

use crate::photo::{load_photo, CropBox, Photo, PhotoLimits};
use crate::photo_frame::{self, FrameError, NormBox};
use crate::{bad_input, CliError};

pub use densebody_export::Format;

/// The output format of `path` (by extension); a usage error if unknown.
pub fn output_format(path: &Path) -> Result<Format, CliError> {
    Format::from_path(path).map_err(|e| CliError {
        code: crate::exit::USAGE,
        message: e.to_string(),
    })
}

/// Where the network and body model come from.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct PipelineOptions {
    /// Network weights (.safetensors). Default: $DENSEBODY_WEIGHTS, else
    /// share/densebody/densebody_default.safetensors next to the binary, else the
    /// checkout's assets/weights/densebody_default.safetensors.
    #[arg(long, value_name = "W.safetensors")]
    pub weights: Option<PathBuf>,
    /// Body model (.safetensors asset, SMPL .npz/.pkl); default: the embedded model.
    #[arg(long, value_name = "MODEL")]
    pub body: Option<PathBuf>,
    /// One network pass per crop instead of averaging it with the mirrored crop's
    /// (faster, slightly less accurate; docs/evaluation.md).
    #[arg(long)]
    pub no_flip_test: bool,
}

/// How the avatar is exported.
#[derive(clap::Args, Debug, Clone)]
pub struct ReconstructOptions {
    /// Skeleton of the exported avatar: mixamo, game-engine, cmu or full.
    #[arg(long, default_value = "full")]
    pub rig: String,
    /// Bind pose of the exported skin: a (the model's A-pose), t (T-pose) or fitted
    /// (the photo's pose). With a and t the photo's pose is the skeleton's pose.
    #[arg(long, default_value = "a")]
    pub rest_pose: String,
    /// Export the shape basis as blend shapes (shape keys).
    #[arg(long)]
    pub shape_keys: bool,
    /// Project the photo onto the mesh as its texture.
    #[arg(long)]
    pub texture: bool,
}

impl ReconstructOptions {
    /// Checks the option values (a usage error, exit code 2, if wrong).
    pub fn validate(&self) -> Result<(), CliError> {
        let usage = |e: densebody_export::ExportError| CliError {
            code: crate::exit::USAGE,
            message: e.to_string(),
        };
        self.rig
            .parse::<densebody_export::RigPreset>()
            .map_err(usage)?;
        self.rest_pose
            .parse::<densebody_export::RestPose>()
            .map_err(usage)?;
        Ok(())
    }
}

/// A fit residual (mm) above which the result is reported as poor.
pub const POOR_RESIDUAL_MM: f64 = 40.0;

/// A fit residual (mm) above which no body is taken to be in the photo (exit 3).
pub const NO_PERSON_RESIDUAL_MM: f64 = 90.0;

/// What one reconstruction produced, besides its files.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The crop of the final network pass, photo pixels.
    pub crop: CropBox,
    /// The crop of the locating pass (None with --bbox).
    pub first_pass: Option<CropBox>,
    /// Mean fitted-to-predicted vertex distance, millimetres.
    pub fit_residual_mm: f64,
    /// Non-fatal problems, e.g. a poor fit.
    pub warnings: Vec<String>,
}

/// Looks for the default network weights (densebody-net's lookup, shared with
/// `train`/`eval`); the list of places tried goes into the error.
pub fn default_weights() -> Result<PathBuf, Vec<PathBuf>> {
    densebody_net::default_weights_path()
}

/// Everything loaded once per run.
pub struct Pipeline {
    model: &'static BodyModel,
    fit_model: densebody_fit::FitModel<'static>,
    mapper: densebody_uvmap::UvMapper,
    predictor: Predictor,
    /// Network inputs averaged per crop (test-time flip averaging).
    views: Vec<crate::tta::View>,
    resolution: u32,
    weights_path: PathBuf,
    /// Bounds on input photos.
    pub limits: PhotoLimits,
}

impl Pipeline {
    /// Loads the body model, the network weights and the UV tables.
    pub fn load(opts: &PipelineOptions) -> anyhow::Result<Pipeline> {
        let model = match &opts.body {
            Some(p) => BodyModel::load(p).map_err(bad_input)?,
            None => densebody_body::default_model()
                .context("the embedded body model cannot be loaded")?,
        };
        // The model lives for the whole process; leaking it lets the prepared fitting
        // model borrow it without a self-referential struct.
        let model: &'static BodyModel = Box::leak(Box::new(model));
        let fit_model = densebody_fit::FitModel::new(model)
            .map_err(|e| bad_input(format!("body model {}: {e}", model.name)))?;
        if std::env::var("DENSEBODY_TEST_PREDICTOR").is_ok_and(|v| v == "template") {
            return Self::with_template_predictor(model, fit_model);
        }
        let weights_path = match &opts.weights {
            Some(p) => p.clone(),
            None => default_weights().map_err(|tried| {
                let list: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
                anyhow::anyhow!(
                    "no network weights found (looked for $DENSEBODY_WEIGHTS and {}): pass --weights W.safetensors",
                    list.join(", ")
                )
            })?,
        };
        if !weights_path.is_file() {
            return Err(bad_input(format!(
                "network weights {} do not exist or are not a file",
                weights_path.display()
            )));
        }
        let net = densebody_net::DenseBodyNet::load(&weights_path).map_err(bad_input)?;
        let resolution = net.cfg.resolution;
        let mapper = densebody_uvmap::UvMapper::for_model(model, resolution).map_err(|e| {
            bad_input(format!(
                "network weights {} do not fit body model {}: {e}",
                weights_path.display(),
                model.name
            ))
        })?;
        check_layout(&weights_path, mapper.layout_id())?;
        let resolution = u32::try_from(resolution).context("network resolution out of range")?;
        let views = crate::tta::views(!opts.no_flip_test, &mapper);
        if !opts.no_flip_test && views.len() == 1 {
            tracing::info!(
                "body model {} has no mirror table: no test-time flip averaging",
                model.name
            );
        }
        Ok(Pipeline {
            model,
            fit_model,
            mapper,
            predictor: Predictor::Net(Box::new(net.to_inference())),
            views,
            resolution,
            weights_path,
            limits: PhotoLimits::default(),
        })
    }

    /// Test-only predictor (DENSEBODY_TEST_PREDICTOR=template): every photo "shows"
    /// the model's rest template standing in the middle of the crop. It exercises
    /// framing, re-sampling, fitting and export without trained weights.
    fn with_template_predictor(
        model: &'static BodyModel,
        fit_model: densebody_fit::FitModel<'static>,
    ) -> anyhow::Result<Pipeline> {
        let resolution = 128;
        let mapper = densebody_uvmap::UvMapper::for_model(model, resolution)?;
        let (lo, hi) = model
            .template
            .iter()
            .fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), v| {
                (
                    std::array::from_fn(|i| lo[i].min(v[i])),
                    std::array::from_fn(|i| hi[i].max(v[i])),
                )
            });
        let centre: [f32; 3] = std::array::from_fn(|i| 0.5 * (lo[i] + hi[i]));
        let scale = 1.6 / (hi[1] - lo[1]).max(1e-6);
        // Model frame (y up, facing +z) to map frame (y down, z away): 180 deg about x.
        let values: Vec<[f32; 3]> = model
            .template
            .iter()
            .map(|v| {
                [
                    (v[0] - centre[0]) * scale,
                    -(v[1] - centre[1]) * scale,
                    -(v[2] - centre[2]) * scale,
                ]
            })
            .collect();
        let map = mapper.render(&values)?;
        Ok(Pipeline {
            model,
            fit_model,
            mapper,
            predictor: Predictor::Template(map),
            views: vec![crate::tta::View::Crop],
            resolution: resolution as u32,
            weights_path: PathBuf::from("test-template-predictor"),
            limits: PhotoLimits::default(),
        })
    }

    /// The body model in use.
    pub fn model(&self) -> &BodyModel {
        self.model
    }

    /// Network input and map resolution.
    pub fn resolution(&self) -> u32 {
        self.resolution
    }

    /// Crop pixels in, position map (R x R x 3, HWC) out: one network pass per
    /// test-time view (the crop, and by default its mirror image), averaged.
    pub fn predict(&self, crop: &RgbImage) -> anyhow::Result<Vec<f32>> {
        let net = match &self.predictor {
            Predictor::Net(net) => net,
            Predictor::Template(map) => return Ok(map.clone()),
        };
        let r = self.resolution as usize;
        let mut maps = Vec::with_capacity(self.views.len());
        for &view in &self.views {
            let input = net_input(&crate::tta::view_image(crop, view));
            let x = densebody_net::Tensor::from_vec(1, r, r, 3, input)?;
            let y = net.run(&x).with_context(|| {
                format!(
                    "network inference with {} failed",
                    self.weights_path.display()
                )
            })?;
            maps.push(y.data);
        }
        Ok(crate::tta::average_views(&self.mapper, &self.views, &maps)?)
    }

    /// The map-frame x, y of the map's body pixels (for framing).
    fn body_extent(&self, map: &[f32]) -> Option<NormBox> {
        let raster = &self.mapper.raster;
        let pts = (0..raster.num_pixels())
            .filter(|&p| raster.in_support(p))
            .map(|p| [map[3 * p], map[3 * p + 1]]);
        photo_frame::xy_extent(pts)
    }

    /// Counts non-finite values on the map's support (a broken network or input).
    fn non_finite(&self, map: &[f32]) -> usize {
        let raster = &self.mapper.raster;
        (0..raster.num_pixels())
            .filter(|&p| {
                raster.in_support(p) && !map[3 * p..3 * p + 3].iter().all(|v| v.is_finite())
            })
            .count()
    }

    /// Reads `path` and reconstructs it (see [`Pipeline::reconstruct`]).
    pub fn reconstruct_file(
        &self,
        path: &Path,
        opts: &ReconstructOptions,
        bbox: Option<[f64; 4]>,
        outputs: &[OutputFile],
        preview: Option<&Path>,
    ) -> anyhow::Result<Outcome> {
        let photo = load_photo(path, &self.limits).map_err(bad_input)?;
        self.reconstruct(&photo, opts, bbox, outputs, preview)
    }

    /// Frames, predicts, fits and writes each of `outputs` to its `write_to` path
    /// (callers pass temp names and rename them on success).
    pub fn reconstruct(
        &self,
        photo: &Photo,
        opts: &ReconstructOptions,
        bbox: Option<[f64; 4]>,
        outputs: &[OutputFile],
        preview: Option<&Path>,
    ) -> anyhow::Result<Outcome> {
        let name = photo.path.display().to_string();
        let predict =
            |crop: &RgbImage| -> Result<Vec<f32>, Box<dyn std::error::Error + Send + Sync>> {
                let map = self
                    .predict(crop)
                    .map_err(|e| -> Box<dyn std::error::Error + Send + Sync> { e.into() })?;
                let bad = self.non_finite(&map);
                if bad > 0 {
                    return Err(format!(
                        "the network predicted {bad} non-finite (NaN/inf) map pixels for {name}"
                    )
                    .into());
                }
                Ok(map)
            };
        let extent = |m: &Vec<f32>| self.body_extent(m);
        let res = self.resolution;
        let framed = match bbox {
            Some(b) => photo_frame::frame_with_box(
                &photo.rgb,
                b,
                res,
                photo_frame::DEFAULT_MARGIN,
                &name,
                predict,
                extent,
            ),
            None => photo_frame::auto_frame(
                &photo.rgb,
                res,
                photo_frame::DEFAULT_MARGIN,
                &name,
                predict,
                extent,
            ),
        }
        .map_err(|e| match e {
            FrameError::NoPerson { .. } => bad_input(e),
            other => anyhow::anyhow!("{other}"),
        })?;
        let targets = self.mapper.resample(&framed.map)?;
        let fit = match densebody_fit::fit_vertices_prepared(
            &self.fit_model,
            &targets,
            None,
            &densebody_fit::FitOptions::default(),
        ) {
            Ok(f) => f,
            // The targets are finite (checked above), so an input the fitter refuses
            // (e.g. a mirror image) means the prediction is no body at all.
            Err(e @ densebody_fit::FitError::Input(_)) => {
                return Err(bad_input(format!(
                    "no person found in {name}: the network's prediction is not a body ({e})"
                )))
            }
            Err(e) => {
                return Err(anyhow::Error::new(e)
                    .context(format!("fitting the body model to {name} failed")))
            }
        };
        let residual = f64::from(fit.residual_mm);
        if !residual.is_finite() || fit.vertices_input.iter().flatten().any(|v| !v.is_finite()) {
            anyhow::bail!("the body fit for {name} diverged (non-finite result)");
        }
        if residual > NO_PERSON_RESIDUAL_MM {
            return Err(bad_input(format!(
                "no person found in {name}: no body fits the network's prediction (fit residual {residual:.0} mm, over {NO_PERSON_RESIDUAL_MM} mm)"
            )));
        }
        let mut warnings = Vec::new();
        if residual > POOR_RESIDUAL_MM {
            warnings.push(format!(
                "poor result: fit residual {residual:.1} mm (over {POOR_RESIDUAL_MM} mm); is one person fully visible? try --bbox"
            ));
        }
        let ctx = crate::pipeline_export::ExportContext {
            model: self.model,
            fit: &fit,
            crop: framed.crop,
            photo,
            opts,
            weights: self
                .weights_path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned()),
        };
        for o in outputs {
            crate::pipeline_export::write(&ctx, &o.write_to)
                .with_context(|| format!("cannot write {}", o.name.display()))?;
        }
        if let Some(p) = preview {
            crate::photo_preview::write_preview(p, &photo.rgb, self.model, &fit, &framed.crop)?;
        }
        Ok(Outcome {
            crop: framed.crop,
            first_pass: framed.first_pass,
            fit_residual_mm: residual,
            warnings,
        })
    }
}

/// One output of a reconstruction: written to `write_to` (a temp name), reported
/// as `name` (the final name).
#[derive(Debug, Clone)]
pub struct OutputFile {
    pub write_to: PathBuf,
    pub name: PathBuf,
}

/// What turns a crop into a map.
enum Predictor {
    Net(Box<densebody_net::InferNet>),
    /// Test-only, see [`Pipeline::with_template_predictor`].
    Template(Vec<f32>),
}

/// Refuses weights trained on another UV layout than the model's (metadata key
/// `uv_layout`; weights without it predate the key and are taken as they are).
fn check_layout(weights: &Path, layout: &str) -> anyhow::Result<()> {
    let bytes = std::fs::read(weights).map_err(|e| {
        bad_input(format!(
            "cannot read network weights {}: {e}",
            weights.display()
        ))
    })?;
    let meta = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| bad_input(format!("network weights {}: {e}", weights.display())))?
        .1;
    let trained = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("uv_layout").cloned());
    match trained {
        Some(l) if l != layout => Err(bad_input(format!(
            "network weights {} were trained for UV layout {l:?}, the body model uses {layout:?}",
            weights.display()
        ))),
        _ => Ok(()),
    }
}

/// The network's input encoding: RGB in [0, 1], NHWC.
pub fn net_input(crop: &RgbImage) -> Vec<f32> {
    crop.as_raw()
        .iter()
        .map(|&v| f32::from(v) / 255.0)
        .collect()
}
