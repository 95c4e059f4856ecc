//! Group renders: several people (2-5 by default) standing, sitting or moving on
//! one floor in a landscape photo, for measuring how well people are found
//! (docs/evaluation.md, "Finding people"). Each person is a body of the single-person
//! renderer (shape, pose, outfit), placed on the floor at their own depth, side
//! position and heading; all of them share one depth test, so nearer people hide
//! farther ones. Per person the ground truth says where they are (the box of what
//! shows of them and of their whole body), how much of them shows and whether they
//! face away; a per-pixel owner map says whose surface each pixel shows.
//!
//! Group `i` depends only on (seed, split, i), from streams apart from those of
//! the single-person sample `i`.

mod files;
#[cfg(test)]
mod tests;

pub use files::{GroupIndex, GroupReader, GroupWriter, GROUP_FORMAT};

use crate::appearance::Outfit;
use crate::background::Canvas;
use crate::camera::{look_at, Camera};
use crate::config::Split;
use crate::degrade::Degradations;
use crate::error::SynthError;
use crate::raster::{ScreenVertex, VisBuffer, NO_FACE};
use crate::rng::{mix64, SampleKey, Stream};
use crate::sample::{degrade_into_image, draw_background_into, Body, Synthesizer, Workspace};
use crate::shade::{antialias_silhouette, shade, vertex_normals, Lights, ShadeInputs};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Most people in one group render (the owner map stores person + 1 in a byte,
/// and more would not fit a photo side by side).
pub const MAX_PEOPLE: usize = 12;

/// A person is *small* below this share of the photo's height (whole body).
pub const SMALL_HEIGHT: f32 = 0.3;
/// A person is *occluded* when less than this share of what would show of them
/// alone (inside the frame) shows.
pub const OCCLUDED_BELOW: f32 = 0.85;
/// A person is *cut off* when less than this share of their whole body's box lies
/// inside the photo.
pub const CUT_OFF_BELOW: f32 = 0.95;

/// The body height the layout sizes people by (metres); sitting or crouching
/// people come out smaller.
const NOMINAL_HEIGHT: f32 = 1.7;

/// Mixed into the seed so group streams never repeat single-sample streams.
const GROUP_TAG: u64 = 0x6772_6f75_7073_0000;

/// How many people a group render holds: `min..=max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PeopleRange {
    pub min: usize,
    pub max: usize,
}

impl std::str::FromStr for PeopleRange {
    type Err = SynthError;
    /// `N` or `A..B` (both inclusive).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            SynthError::Config(format!(
                "people '{s}': expected N or A..B (e.g. 2..5), 1 to {MAX_PEOPLE}"
            ))
        };
        let (a, b) = match s.split_once("..") {
            Some((a, b)) => (a, b.trim_start_matches('=')),
            None => (s, s),
        };
        let range = PeopleRange {
            min: a.trim().parse().map_err(|_| bad())?,
            max: b.trim().parse().map_err(|_| bad())?,
        };
        if range.min == 0 || range.min > range.max || range.max > MAX_PEOPLE {
            return Err(bad());
        }
        Ok(range)
    }
}

/// What a group render looks like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GroupConfig {
    /// Photo width and height, pixels.
    pub width: usize,
    pub height: usize,
    pub people: PeopleRange,
}

impl Default for GroupConfig {
    fn default() -> Self {
        GroupConfig {
            width: 960,
            height: 640,
            people: PeopleRange { min: 2, max: 5 },
        }
    }
}

impl GroupConfig {
    /// Checks value ranges; returns a config error naming the bad field.
    pub fn validate(&self) -> Result<(), SynthError> {
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if !(64..=4096).contains(&v) {
                return Err(SynthError::Config(format!(
                    "group photo {name} {v} is outside 64..=4096"
                )));
            }
        }
        let p = self.people;
        if p.min == 0 || p.min > p.max || p.max > MAX_PEOPLE {
            return Err(SynthError::Config(format!(
                "people {}..{} is not a range within 1..{MAX_PEOPLE}",
                p.min, p.max
            )));
        }
        Ok(())
    }
}

/// The ground truth of one person of a group render.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupPerson {
    /// Box of the pixels that show the person (x, y, w, h, photo pixels); None when
    /// nothing of them shows.
    pub box_visible: Option<[f32; 4]>,
    /// Box of the whole body projected, not clipped to the photo (x, y, w, h).
    pub box_full: [f32; 4],
    /// Pixels that show the person.
    pub visible_pixels: u64,
    /// `visible_pixels` over the pixels the person would cover alone (inside the
    /// frame): 1 unless someone nearer hides part of them.
    pub visible_fraction: f32,
    /// Share of `box_full` inside the photo.
    pub in_frame_fraction: f32,
    /// `box_full`'s height over the photo's height.
    pub height_fraction: f32,
    /// Whether the person's front faces away from the camera.
    pub facing_away: bool,
    /// Camera depth of the pelvis, metres.
    pub depth: f32,
    /// The 24 SMPL-named joints, camera frame (x right, y down, z forward), metres.
    pub joints_3d: Vec<[f32; 3]>,
    /// The same joints in the photo, pixels (they may lie outside it).
    pub joints_2d: Vec<[f32; 2]>,
    /// "procedural" or "clip:NAME#FRAME".
    pub pose_source: String,
}

impl GroupPerson {
    /// Below [`SMALL_HEIGHT`] of the photo's height.
    pub fn is_small(&self) -> bool {
        self.height_fraction < SMALL_HEIGHT
    }

    /// Partly hidden by nearer people ([`OCCLUDED_BELOW`]).
    pub fn is_occluded(&self) -> bool {
        self.visible_fraction < OCCLUDED_BELOW
    }

    /// Partly outside the photo ([`CUT_OFF_BELOW`]).
    pub fn is_cut_off(&self) -> bool {
        self.in_frame_fraction < CUT_OFF_BELOW
    }
}

/// Metadata of one group render (one JSON line of its meta.jsonl).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupMeta {
    pub index: u64,
    pub seed: u64,
    pub split: Split,
    pub width: usize,
    pub height: usize,
    pub camera: Camera,
    pub background: String,
    pub degradations: Degradations,
    /// In the order drawn (not by position); person `k` owns the pixels whose
    /// owner value is `k + 1`.
    pub people: Vec<GroupPerson>,
}

/// A generated group render.
#[derive(Debug, Clone)]
pub struct GroupSample {
    /// RGB8, row-major HWC, `meta.width` x `meta.height`.
    pub image: Vec<u8>,
    /// Per pixel whose surface it shows: 0 nobody, `k + 1` person `k`.
    pub owners: Vec<u8>,
    pub meta: GroupMeta,
}

/// A person placed in the scene: their body's vertices and joints in the world.
struct Placed {
    key: SampleKey,
    vertices: Vec<[f32; 3]>,
    joints: Vec<[f32; 3]>,
    pose_source: String,
}

impl Synthesizer {
    /// Generates group render `index` of (seed, split). The result depends only on
    /// (seed, split, index) and `group`.
    pub fn generate_group(
        &self,
        group: &GroupConfig,
        seed: u64,
        split: Split,
        index: u64,
        ws: &mut Workspace,
    ) -> Result<GroupSample, SynthError> {
        group.validate()?;
        let scene = SampleKey {
            seed: mix64(seed ^ GROUP_TAG),
            split,
            index,
        };
        let (w, h) = (group.width, group.height);
        let mut rng = scene.rng(Stream::Camera);
        let camera = group_camera(w, h, &mut rng);
        let n = rng.random_range(group.people.min..=group.people.max);
        let mut placed = Vec::with_capacity(n);
        // Image x (-1 left edge .. 1 right edge) of each person placed so far.
        let mut columns: Vec<f32> = Vec::with_capacity(n);
        for j in 0..n {
            let key = SampleKey {
                seed: mix64(scene.seed ^ mix64(j as u64 + 1)),
                split,
                index,
            };
            let body = self.sample_body(key)?;
            // Some people small (far), the rest from mid-size to filling the frame.
            let share = if rng.random::<f32>() < 0.3 {
                rng.random_range(0.18f32..SMALL_HEIGHT)
            } else {
                rng.random_range(SMALL_HEIGHT..0.95)
            };
            let depth = (camera.fy * NOMINAL_HEIGHT / (share * h as f32)).max(1.2);
            // Some stand behind or in front of someone already placed (overlaps);
            // the others anywhere across the frame, a few at its edges (cut off).
            let column = if j > 0 && rng.random::<f32>() < 0.45 {
                let near = columns[rng.random_range(0..columns.len())];
                (near + rng.random_range(-0.2f32..0.2)).clamp(-1.0, 1.0)
            } else if rng.random::<f32>() < 0.2 {
                rng.random_range(0.85f32..1.05) * if rng.random() { 1.0 } else { -1.0 }
            } else {
                rng.random_range(-0.85f32..0.85)
            };
            columns.push(column);
            let heading = rng.random_range(0.0..std::f32::consts::TAU);
            let x = column * (w as f32 * 0.5) * depth / camera.fx;
            placed.push(place(body, heading, [x, -depth], key));
        }
        self.render_group(scene, group, &camera, &placed, ws)
    }

    /// Draws the placed people through `camera` over the scene's background, and
    /// measures what shows of each.
    fn render_group(
        &self,
        scene: SampleKey,
        group: &GroupConfig,
        camera: &Camera,
        placed: &[Placed],
        ws: &mut Workspace,
    ) -> Result<GroupSample, SynthError> {
        let model = self.model();
        let (w, h) = (group.width, group.height);
        let nv = model.num_vertices();
        let nf = model.faces.len();
        // The floor is world y = 0: every person stands on it.
        let background = draw_background_into(scene, camera, 0.0, ws);

        ws.cam_verts.clear();
        ws.screen.clear();
        for p in placed {
            for &v in &p.vertices {
                let c = camera.to_camera(v);
                let q = camera.project(c);
                ws.cam_verts.push(c);
                ws.screen.push(ScreenVertex {
                    x: q[0],
                    y: q[1],
                    inv_z: 1.0 / c[2],
                });
            }
        }
        let mut vis = ws.vis.take().unwrap_or_else(|| VisBuffer::new(w, h));
        vis.reset(w, h);
        for k in 0..placed.len() {
            vis.draw_numbered(
                &ws.screen[k * nv..(k + 1) * nv],
                &model.faces,
                true,
                (k * nf) as u32,
            );
        }
        let owners: Vec<u8> = vis
            .face
            .iter()
            .map(|&f| {
                if f == NO_FACE {
                    0
                } else {
                    (f as usize / nf + 1) as u8
                }
            })
            .collect();

        let lights = Lights::sample(&mut scene.rng(Stream::Appearance));
        let mut canvas = Canvas {
            width: w,
            height: h,
            rgb: &mut ws.rgb,
        };
        // Each person is shaded on the pixels they own, with their own outfit.
        let mut own = VisBuffer::new(w, h);
        let mut alone = VisBuffer::new(w, h);
        let mut people = Vec::with_capacity(placed.len());
        for (k, p) in placed.iter().enumerate() {
            let verts = k * nv..(k + 1) * nv;
            vertex_normals(&ws.cam_verts[verts.clone()], &model.faces, &mut ws.normals);
            let outfit = Outfit::sample(&mut p.key.rng(Stream::Appearance));
            outfit.assign(self.regions(), &mut ws.materials);
            let first = (k * nf) as u32;
            own.reset(w, h);
            for (o, &f) in own.face.iter_mut().zip(&vis.face) {
                if f != NO_FACE && f >= first && f - first < nf as u32 {
                    *o = f - first;
                }
            }
            shade(
                &mut canvas,
                &ShadeInputs {
                    vis: &own,
                    screen: &ws.screen[verts.clone()],
                    cam_verts: &ws.cam_verts[verts.clone()],
                    normals: &ws.normals,
                    pattern_coords: &model.template,
                    materials: &ws.materials,
                    faces: &model.faces,
                    outfit: &outfit,
                    lights: &lights,
                },
            );
            alone.reset(w, h);
            alone.draw(&ws.screen[verts.clone()], &model.faces, true);
            people.push(truth(
                p,
                camera,
                &ws.screen[verts],
                &owners,
                (k + 1) as u8,
                alone.coverage(),
            ));
        }
        antialias_silhouette(&mut canvas, &vis, &mut ws.tmp);
        ws.vis = Some(vis);
        let (image, degradations) = degrade_into_image(scene, self.config().degrade, (w, h), ws)?;
        Ok(GroupSample {
            image,
            owners,
            meta: GroupMeta {
                index: scene.index,
                seed: scene.seed,
                split: scene.split,
                width: w,
                height: h,
                camera: camera.clone(),
                background: background.to_string(),
                degradations,
                people,
            },
        })
    }
}

/// The group photo's camera: eye height 0.9-1.8 m over the floor (y = 0), looking
/// along -z, tilted down by up to 10 degrees, a horizontal field of view of
/// 45-65 degrees, square pixels, centred principal point.
fn group_camera(width: usize, height: usize, rng: &mut impl Rng) -> Camera {
    let hfov = rng.random_range(45f32..65.0).to_radians();
    let focal = width as f32 * 0.5 / (hfov * 0.5).tan();
    let eye_height = rng.random_range(0.9f32..1.8);
    let tilt = rng.random_range(0f32..10.0).to_radians();
    let roll = rng.random_range(-3f32..3.0).to_radians();
    let eye = [0.0, eye_height, 0.0];
    let target = [0.0, eye_height - 10.0 * tilt.tan(), -10.0];
    let (rotation, translation) = look_at(eye, target, roll);
    Camera {
        fx: focal,
        fy: focal,
        cx: width as f32 * 0.5,
        cy: height as f32 * 0.5,
        width,
        height,
        rotation,
        translation,
    }
}

/// Turns a body by `heading` about the vertical through its pelvis and sets it on
/// the floor (its lowest vertex at y = 0) with the pelvis over `floor_xz`.
fn place(body: Body, heading: f32, floor_xz: [f32; 2], key: SampleKey) -> Placed {
    let root = body.joints24[0];
    let (s, c) = heading.sin_cos();
    let turn = |v: [f32; 3]| {
        let (x, z) = (v[0] - root[0], v[2] - root[2]);
        [c * x + s * z, v[1], -s * x + c * z]
    };
    let mut vertices: Vec<[f32; 3]> = body.posed.vertices.iter().map(|&v| turn(v)).collect();
    let mut joints: Vec<[f32; 3]> = body.joints24.iter().map(|&v| turn(v)).collect();
    let floor = vertices.iter().map(|v| v[1]).fold(f32::MAX, f32::min);
    for v in vertices.iter_mut().chain(joints.iter_mut()) {
        *v = [v[0] + floor_xz[0], v[1] - floor, v[2] + floor_xz[1]];
    }
    Placed {
        key,
        vertices,
        joints,
        pose_source: body.sampled.source,
    }
}

/// The ground truth of person `p` (`owner` in `owners`; `screen` their projected
/// vertices; `alone` the pixels they cover with nobody else drawn).
fn truth(
    p: &Placed,
    camera: &Camera,
    screen: &[ScreenVertex],
    owners: &[u8],
    owner: u8,
    alone: usize,
) -> GroupPerson {
    let (w, h) = (camera.width, camera.height);
    let mut visible = 0u64;
    let mut vbox = [usize::MAX, usize::MAX, 0, 0];
    for (i, _) in owners.iter().enumerate().filter(|(_, &o)| o == owner) {
        let (x, y) = (i % w, i / w);
        visible += 1;
        vbox = [
            vbox[0].min(x),
            vbox[1].min(y),
            vbox[2].max(x),
            vbox[3].max(y),
        ];
    }
    let box_visible = (visible > 0).then(|| {
        [
            vbox[0] as f32,
            vbox[1] as f32,
            (vbox[2] + 1 - vbox[0]) as f32,
            (vbox[3] + 1 - vbox[1]) as f32,
        ]
    });
    let mut full = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
    for s in screen {
        full = [
            full[0].min(s.x),
            full[1].min(s.y),
            full[2].max(s.x),
            full[3].max(s.y),
        ];
    }
    let area = ((full[2] - full[0]) * (full[3] - full[1])).max(1e-6);
    let inside = (full[2].min(w as f32) - full[0].max(0.0)).max(0.0)
        * (full[3].min(h as f32) - full[1].max(0.0)).max(0.0);
    let joints_3d: Vec<[f32; 3]> = p.joints.iter().map(|&j| camera.to_camera(j)).collect();
    let joints_2d = joints_3d.iter().map(|&j| camera.project(j)).collect();
    GroupPerson {
        box_visible,
        box_full: [full[0], full[1], full[2] - full[0], full[3] - full[1]],
        visible_pixels: visible,
        visible_fraction: if alone > 0 {
            (visible as f32 / alone as f32).min(1.0)
        } else {
            0.0
        },
        in_frame_fraction: (inside / area).clamp(0.0, 1.0),
        height_fraction: (full[3] - full[1]) / h as f32,
        facing_away: faces_away(&joints_3d, camera),
        depth: joints_3d[0][2],
        joints_3d,
        joints_2d,
        pose_source: p.pose_source.clone(),
    }
}

/// Whether a body (its 24 SMPL joints, camera frame) turns its front away from
/// the camera: its forward direction (left-to-right across the hips and shoulders
/// crossed with up) points away from the line to the camera.
fn faces_away(joints: &[[f32; 3]], camera: &Camera) -> bool {
    // SMPL order: 1 left hip, 2 right hip, 16 left shoulder, 17 right shoulder.
    let across: [f32; 3] =
        std::array::from_fn(|a| joints[1][a] + joints[16][a] - joints[2][a] - joints[17][a]);
    let r = &camera.rotation;
    let up = [r[0][1], r[1][1], r[2][1]];
    let forward = [
        across[1] * up[2] - across[2] * up[1],
        across[2] * up[0] - across[0] * up[2],
        across[0] * up[1] - across[1] * up[0],
    ];
    let to_camera = [-joints[0][0], -joints[0][1], -joints[0][2]];
    forward[0] * to_camera[0] + forward[1] * to_camera[1] + forward[2] * to_camera[2] < 0.0
}
