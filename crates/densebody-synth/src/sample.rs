//! One synthetic sample: shape + pose -> posed mesh -> camera and crop -> rendered
//! photo-like image, plus its ground truth (UV position map, joints, parameters).

use crate::appearance::{Outfit, RegionTable};
use crate::background::{draw_background, draw_occluders, resize_bilinear, Canvas};
use crate::camera::{sample_camera, Camera, Crop};
use crate::config::{Split, SynthConfig};
use crate::degrade::{apply_float, jpeg_roundtrip, Degradations};
use crate::error::SynthError;
use crate::fastpose::{FastPosed, FastPoser};
use crate::pose::{PoseSources, SampledPose};
use crate::raster::{ScreenVertex, VisBuffer};
use crate::rng::{SampleKey, Stream};
use crate::shade::{antialias_silhouette, shade, vertex_normals, Lights, ShadeInputs};
use densebody_body::BodyModel;
use densebody_uvmap::{CropBox, CropFrame, Intrinsics, UvMapper};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Per-sample metadata and ground truth (one JSON line in a shard's meta.jsonl).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleMeta {
    /// Sample index within (seed, split).
    pub index: u64,
    pub seed: u64,
    pub split: Split,
    /// Shape coefficients (K of them).
    pub beta: Vec<f32>,
    /// Name of the rig `theta` is for.
    pub rig: String,
    /// Per-joint axis-angle rotations of `rig` (model pose convention).
    pub theta: Vec<[f32; 3]>,
    /// "procedural" or "clip:NAME#FRAME".
    pub pose_source: String,
    /// The 24 SMPL-named joints, camera frame (OpenCV: x right, y down, z forward), metres.
    pub joints_3d: Vec<[f32; 3]>,
    /// The same joints projected into the sample image, pixels (pixel centres at +0.5).
    pub joints_2d: Vec<[f32; 2]>,
    pub camera: Camera,
    pub crop: Crop,
    /// Camera depth of the root joint (pelvis), metres: the map's z reference.
    pub root_depth: f32,
    pub background: String,
    pub occluders: usize,
    pub degradations: Degradations,
}

/// A generated sample.
#[derive(Debug, Clone)]
pub struct Sample {
    /// RGB8, row-major HWC, `resolution` x `resolution`.
    pub image: Vec<u8>,
    pub resolution: usize,
    /// UV position map, f32 HWC, `map_resolution` x `map_resolution` x 3, crop frame
    /// (densebody_uvmap::crop): x, y in [-1, 1] over the image, z relative to the root.
    pub map: Vec<f32>,
    pub map_resolution: usize,
    pub meta: SampleMeta,
}

/// Reusable buffers of one worker (no per-sample allocation of the large arrays).
#[derive(Default)]
pub struct Workspace {
    pub(crate) vis: Option<VisBuffer>,
    pub(crate) screen: Vec<ScreenVertex>,
    pub(crate) cam_verts: Vec<[f32; 3]>,
    pub(crate) normals: Vec<[f32; 3]>,
    pub(crate) materials: Vec<u8>,
    pub(crate) rgb: Vec<f32>,
    pub(crate) bg: Vec<f32>,
    pub(crate) tmp: Vec<f32>,
}

/// Generates samples for one body model and configuration. Immutable and shareable.
pub struct Synthesizer {
    model: Arc<BodyModel>,
    config: SynthConfig,
    poses: PoseSources,
    regions: RegionTable,
    mapper: Arc<UvMapper>,
    poser: FastPoser,
}

impl Synthesizer {
    /// Prepares a synthesizer. Clips must be retargeted to the rig of the model's
    /// 24 SMPL-named joints (their ground-truth joints come from that rig).
    pub fn new(
        model: Arc<BodyModel>,
        config: SynthConfig,
        poses: PoseSources,
    ) -> Result<Self, SynthError> {
        config.validate()?;
        let mapper =
            UvMapper::for_model(&model, config.map_resolution).map_err(|e| SynthError::Model {
                model: model.name.clone(),
                problem: format!("UV tables: {e}"),
            })?;
        Self::with_mapper(model, config, poses, Arc::new(mapper))
    }

    /// Like [`Synthesizer::new`] with prebuilt UV tables (their resolution wins).
    pub fn with_mapper(
        model: Arc<BodyModel>,
        mut config: SynthConfig,
        poses: PoseSources,
        mapper: Arc<UvMapper>,
    ) -> Result<Self, SynthError> {
        config.map_resolution = mapper.resolution();
        config.validate()?;
        if model.smpl24.names.len() != 24 {
            return Err(SynthError::Model {
                model: model.name.clone(),
                problem: format!(
                    "has {} SMPL-named joints, expected 24",
                    model.smpl24.names.len()
                ),
            });
        }
        if mapper.raster.num_vertices != model.num_vertices() {
            return Err(SynthError::Model {
                model: model.name.clone(),
                problem: "UV tables were built for another mesh".into(),
            });
        }
        for c in &poses.clips {
            if c.rig != model.smpl24.rig {
                return Err(SynthError::Config(format!(
                    "clip '{}' is for rig {}, but the 24 SMPL joints come from rig {}",
                    c.name, c.rig, model.smpl24.rig
                )));
            }
        }
        if poses.procedural.rig() != model.smpl24.rig {
            return Err(SynthError::Config(
                "procedural poses must use the rig of the 24 SMPL joints".into(),
            ));
        }
        let regions = RegionTable::new(&model)?;
        let poser = FastPoser::new(&model, model.smpl24.rig)?;
        Ok(Synthesizer {
            poser,
            model,
            config,
            poses,
            regions,
            mapper,
        })
    }

    pub fn config(&self) -> &SynthConfig {
        &self.config
    }

    pub fn model(&self) -> &BodyModel {
        &self.model
    }

    pub fn mapper(&self) -> &UvMapper {
        &self.mapper
    }

    pub fn poses(&self) -> &PoseSources {
        &self.poses
    }

    /// Generates sample `index` of (seed, split) with fresh buffers.
    pub fn generate(&self, seed: u64, split: Split, index: u64) -> Result<Sample, SynthError> {
        self.generate_with(SampleKey { seed, split, index }, &mut Workspace::default())
    }

    /// Generates one sample reusing `ws`. The result depends only on `key`.
    pub fn generate_with(&self, key: SampleKey, ws: &mut Workspace) -> Result<Sample, SynthError> {
        let model = &*self.model;
        let cfg = &self.config;
        let res = cfg.resolution;
        let Body {
            beta,
            sampled,
            posed,
            joints24,
        } = self.sample_body(key)?;

        let mut rng = key.rng(Stream::Camera);
        let (camera, crop) = sample_camera(&posed.vertices, res, cfg.margin, key.split, &mut rng);

        ws.cam_verts.clear();
        ws.cam_verts
            .extend(posed.vertices.iter().map(|&v| camera.to_camera(v)));
        let (image, background, occluders, degradations) = if cfg.render_image {
            self.render_image(key, &posed.vertices, &camera, ws)?
        } else {
            // The grey of an empty crop; the image streams are not drawn.
            (vec![128u8; res * res * 3], "none", 0, Degradations::none())
        };

        let joints_3d: Vec<[f32; 3]> = joints24.iter().map(|&j| camera.to_camera(j)).collect();
        let joints_2d: Vec<[f32; 2]> = joints_3d.iter().map(|&j| camera.project(j)).collect();
        let root_depth = joints_3d[0][2];
        let frame = self.crop_frame(&camera, root_depth)?;
        let crop_verts = frame
            .points_to_map(&ws.cam_verts)
            .map_err(|e| SynthError::Config(format!("crop frame: {e}")))?;
        let map = self
            .mapper
            .render(&crop_verts)
            .map_err(|e| SynthError::Config(format!("position map: {e}")))?;

        let rig_name = model.rigs[sampled.rig].name.clone();
        Ok(Sample {
            image,
            resolution: res,
            map,
            map_resolution: self.mapper.resolution(),
            meta: SampleMeta {
                index: key.index,
                seed: key.seed,
                split: key.split,
                beta,
                rig: rig_name,
                theta: sampled.pose.rotations,
                pose_source: sampled.source,
                joints_3d,
                joints_2d,
                camera,
                crop,
                root_depth,
                background: background.to_string(),
                occluders,
                degradations,
            },
        })
    }

    /// The shaped, posed body of `key` (its shape and pose streams).
    pub(crate) fn sample_body(&self, key: SampleKey) -> Result<Body, SynthError> {
        let model = &*self.model;
        let cfg = &self.config;
        let mut rng = key.rng(Stream::Shape);
        let normal = Normal::new(0.0f32, cfg.beta_sd.max(1e-6))
            .map_err(|e| SynthError::Config(e.to_string()))?;
        let beta: Vec<f32> = (0..model.num_shapes)
            .map(|_| normal.sample(&mut rng).clamp(-cfg.beta_clip, cfg.beta_clip))
            .collect();

        let mut rng = key.rng(Stream::Pose);
        let sampled = self.poses.sample(key.split, cfg.clip_probability, &mut rng);
        let posed = self.poser.pose(model, &beta, &sampled.pose)?;
        let joints24 = model.smpl24_joints(&posed.joints);
        Ok(Body {
            beta,
            sampled,
            posed,
            joints24,
        })
    }

    pub(crate) fn regions(&self) -> &RegionTable {
        &self.regions
    }

    /// The photo-like image of a posed sample (`ws.cam_verts` already in the
    /// camera frame): screen projection, visibility, shading, background,
    /// occluders, degradations. Returns (image, background name, occluders, degradations).
    fn render_image(
        &self,
        key: SampleKey,
        vertices: &[[f32; 3]],
        camera: &Camera,
        ws: &mut Workspace,
    ) -> Result<(Vec<u8>, &'static str, usize, Degradations), SynthError> {
        let model = &*self.model;
        let cfg = &self.config;
        let res = cfg.resolution;
        let floor_y = vertices.iter().map(|v| v[1]).fold(f32::MAX, f32::min);
        let background = draw_background_into(key, camera, floor_y, ws);
        ws.screen.clear();
        ws.screen.extend(ws.cam_verts.iter().map(|&p| {
            let q = camera.project(p);
            ScreenVertex {
                x: q[0],
                y: q[1],
                inv_z: 1.0 / p[2],
            }
        }));
        let vis = ws.vis.get_or_insert_with(|| VisBuffer::new(res, res));
        vis.reset(res, res);
        vis.draw(&ws.screen, &model.faces, true);
        vertex_normals(&ws.cam_verts, &model.faces, &mut ws.normals);

        let mut rng = key.rng(Stream::Appearance);
        let outfit = Outfit::sample(&mut rng);
        let lights = Lights::sample(&mut rng);
        outfit.assign(&self.regions, &mut ws.materials);

        let mut canvas = Canvas {
            width: res,
            height: res,
            rgb: &mut ws.rgb,
        };
        shade(
            &mut canvas,
            &ShadeInputs {
                vis,
                screen: &ws.screen,
                cam_verts: &ws.cam_verts,
                normals: &ws.normals,
                pattern_coords: &model.template,
                materials: &ws.materials,
                faces: &model.faces,
                outfit: &outfit,
                lights: &lights,
            },
        );
        antialias_silhouette(&mut canvas, vis, &mut ws.tmp);

        let mut rng = key.rng(Stream::Occluder);
        let mut occluders = 0;
        if rng.random::<f32>() < cfg.occluder_probability {
            let mut bbox = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
            for s in &ws.screen {
                bbox = [
                    bbox[0].min(s.x),
                    bbox[1].min(s.y),
                    bbox[2].max(s.x),
                    bbox[3].max(s.y),
                ];
            }
            occluders = draw_occluders(&mut canvas, bbox, &mut rng);
        }

        let (image, degradations) = degrade_into_image(key, cfg.degrade, (res, res), ws)?;
        Ok((image, background, occluders, degradations))
    }

    /// The crop frame of a sample: the sample image is the crop (box = whole image).
    pub fn crop_frame(&self, camera: &Camera, root_depth: f32) -> Result<CropFrame, SynthError> {
        sample_crop_frame(camera, root_depth)
    }
}

/// The shaped, posed body of one sample key.
pub(crate) struct Body {
    pub beta: Vec<f32>,
    pub sampled: SampledPose,
    pub posed: FastPosed,
    /// The 24 SMPL-named joints, world.
    pub joints24: Vec<[f32; 3]>,
}

/// Draws the background of `key` seen through `camera` (its width x height) into
/// `ws.rgb`; returns its kind. The background is drawn at half resolution and
/// upsampled: 4x cheaper, and its softness reads like depth of field behind the
/// in-focus people.
pub(crate) fn draw_background_into(
    key: SampleKey,
    camera: &Camera,
    floor_y: f32,
    ws: &mut Workspace,
) -> &'static str {
    let (w, h) = (camera.width, camera.height);
    let (half_w, half_h) = (w.div_ceil(2), h.div_ceil(2));
    ws.bg.clear();
    ws.bg.resize(half_w * half_h * 3, 0.0);
    let mut half_cam = camera.clone();
    let (kx, ky) = (half_w as f32 / w as f32, half_h as f32 / h as f32);
    (half_cam.fx, half_cam.fy, half_cam.cx, half_cam.cy) = (
        camera.fx * kx,
        camera.fy * ky,
        camera.cx * kx,
        camera.cy * ky,
    );
    (half_cam.width, half_cam.height) = (half_w, half_h);
    let mut rng = key.rng(Stream::Background);
    let background = draw_background(
        &mut Canvas {
            width: half_w,
            height: half_h,
            rgb: &mut ws.bg,
        },
        &half_cam,
        floor_y,
        &mut rng,
    );
    ws.rgb.clear();
    ws.rgb.resize(w * h * 3, 0.0);
    resize_bilinear(&ws.bg, half_w, half_h, &mut ws.rgb, w, h);
    background
}

/// The 8-bit image of `ws.rgb` (`w` x `h`) after the degradations of `key` (none
/// unless `degrade`).
pub(crate) fn degrade_into_image(
    key: SampleKey,
    degrade: bool,
    (w, h): (usize, usize),
    ws: &mut Workspace,
) -> Result<(Vec<u8>, Degradations), SynthError> {
    let mut rng = key.rng(Stream::Degrade);
    let degradations = if degrade {
        Degradations::sample(&mut rng)
    } else {
        Degradations::none()
    };
    let mut image = Vec::new();
    apply_float(
        &mut ws.rgb,
        w,
        h,
        &degradations,
        rng.random(),
        &mut ws.tmp,
        &mut image,
    );
    if degradations.jpeg_quality > 0 {
        jpeg_roundtrip(&mut image, w, h, degradations.jpeg_quality)?;
    }
    Ok((image, degradations))
}

/// The crop frame (densebody_uvmap) of a sample from its metadata.
pub fn sample_crop_frame(camera: &Camera, root_depth: f32) -> Result<CropFrame, SynthError> {
    CropFrame::new(
        Intrinsics {
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
        },
        CropBox {
            x: 0.0,
            y: 0.0,
            w: camera.width as f64,
            h: camera.height as f64,
        },
        root_depth,
    )
    .map_err(|e| SynthError::Config(format!("crop frame: {e}")))
}
