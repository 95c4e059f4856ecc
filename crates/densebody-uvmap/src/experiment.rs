//! The re-sampling error experiment (DenseBody paper, figure 3): rasterise
//! random posed bodies into maps, re-sample the vertices, compare.
//!
//! Maps here hold metres (the crop frame is a similarity up to perspective, so
//! the error in mm is the same figure the network's maps would lose).

use crate::error::{Result, UvMapError};
use crate::UvMapper;
use densebody_body::{BodyModel, Pose, UvLayout};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::time::Instant;

/// One result row.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorRow {
    pub layout: String,
    pub resolution: usize,
    /// Mean vertex re-sampling error over all vertices of all samples, mm.
    pub mean_mm: f64,
    /// Max vertex re-sampling error, mm.
    pub max_mm: f64,
    /// 99th percentile, mm.
    pub p99_mm: f64,
    /// Mean over torso, arm and leg vertices only (no head, hands, feet), mm.
    pub body_mean_mm: f64,
    /// Fraction of the square covered by triangles.
    pub coverage: f64,
    /// Vertices whose corners all needed a fallback (nearest texel / neighbours).
    pub fallback_vertices: usize,
    /// Table construction time, ms.
    pub build_ms: f64,
    /// Mean time to rasterise one map, ms.
    pub render_ms: f64,
    /// Mean time to re-sample one map, ms.
    pub resample_ms: f64,
}

/// A random body: beta ~ N(0, 1) (clipped to +-2.5), every joint of the fitting
/// rig rotated by N(0, sigma) per axis-angle component. Returns posed vertices.
pub fn random_body(model: &BodyModel, rng: &mut impl Rng, sigma: f32) -> Result<Vec<[f32; 3]>> {
    let rig = model.rig_index("body").unwrap_or(model.fit_rig);
    let nj = model
        .rigs
        .get(rig)
        .map(|r| r.joint_names.len())
        .ok_or_else(|| UvMapError::Param(format!("model '{}' has no fitting rig", model.name)))?;
    let unit = Normal::new(0.0f32, 1.0).map_err(|e| UvMapError::Param(e.to_string()))?;
    let beta: Vec<f32> = (0..model.num_shapes)
        .map(|_| unit.sample(rng).clamp(-2.5, 2.5))
        .collect();
    let mut pose = Pose::rest(nj);
    for r in pose.rotations.iter_mut() {
        *r = [0, 1, 2].map(|_| unit.sample(rng) * sigma);
    }
    Ok(model.pose(rig, &beta, &pose)?.vertices)
}

/// Random posed bodies for the experiment (deterministic in `seed`).
pub fn sample_bodies(
    model: &BodyModel,
    samples: usize,
    seed: u64,
    sigma: f32,
) -> Result<Vec<Vec<[f32; 3]>>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..samples)
        .map(|_| random_body(model, &mut rng, sigma))
        .collect()
}

/// The mirror image of a posed body through x = 0, vertex for vertex: vertex i of
/// the result is vertex `mirror[i]` with x negated (what `UvMapper::flip_map`
/// should turn a body's map into).
pub fn mirror_body(vertices: &[[f32; 3]], mirror: &[u32]) -> Vec<[f32; 3]> {
    mirror
        .iter()
        .map(|&o| {
            let p = vertices[o as usize];
            [-p[0], p[1], p[2]]
        })
        .collect()
}

/// Measures one layout at one resolution on pre-sampled bodies.
pub fn measure(
    model: &BodyModel,
    layout: &UvLayout,
    resolution: usize,
    bodies: &[Vec<[f32; 3]>],
) -> Result<ErrorRow> {
    if bodies.is_empty() {
        return Err(UvMapError::Param(
            "the experiment needs at least one sample".into(),
        ));
    }
    let t0 = Instant::now();
    let mapper = UvMapper::new(model, layout, resolution)?;
    let build_ms = t0.elapsed().as_secs_f64() * 1e3;
    let parts = crate::masks::vertex_parts(model)?;
    // Part ids 1, 6, 7, 12, 13: head, hands, feet (crate::masks::PART_NAMES).
    let is_body: Vec<bool> = parts
        .iter()
        .map(|p| !matches!(p, 1 | 6 | 7 | 12 | 13))
        .collect();
    let (mut body_sum, mut body_n) = (0.0f64, 0usize);
    let mut errs: Vec<f32> = Vec::with_capacity(bodies.len() * model.num_vertices());
    let (mut render_s, mut resample_s) = (0.0f64, 0.0f64);
    let mut map = vec![0.0f32; mapper.map_len()];
    for verts in bodies {
        let t = Instant::now();
        mapper.render_into(verts, &mut map)?;
        render_s += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let back = mapper.resample(&map)?;
        resample_s += t.elapsed().as_secs_f64();
        let first = errs.len();
        errs.extend(back.iter().zip(verts).map(|(a, b)| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() * 1e3
        }));
        for (e, &b) in errs[first..].iter().zip(&is_body) {
            if b {
                body_sum += *e as f64;
                body_n += 1;
            }
        }
    }
    let mean = errs.iter().map(|&e| e as f64).sum::<f64>() / errs.len() as f64;
    let max = errs.iter().copied().fold(0.0f32, f32::max) as f64;
    errs.sort_unstable_by(f32::total_cmp);
    let p99 = errs[((errs.len() - 1) as f64 * 0.99) as usize] as f64;
    let s = &mapper.stats;
    let n = bodies.len() as f64;
    Ok(ErrorRow {
        layout: layout.id.clone(),
        resolution,
        mean_mm: mean,
        max_mm: max,
        p99_mm: p99,
        body_mean_mm: if body_n > 0 {
            body_sum / body_n as f64
        } else {
            0.0
        },
        coverage: mapper.raster.coverage(),
        fallback_vertices: s.neighbour_vertices + s.copied_vertices,
        build_ms,
        render_ms: render_s * 1e3 / n,
        resample_ms: resample_s * 1e3 / n,
    })
}
