//! Fitting to an arbitrary triangle mesh (no shared topology): ICP with two-sided
//! closest points (model vertices -> nearest surface sample, surface samples ->
//! nearest model vertex) around the same Levenberg-Marquardt solver.

use crate::eval::{pose_model, Frame, State, VertexSet};
use crate::prepared::FitModel;
use crate::solve::{self, Corr, SolveStats};
use crate::{result, FitError, FitOptions, FitResult};
use densebody_body::BodyModel;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Vector3};

/// Options of [`fit_mesh`].
#[derive(Debug, Clone)]
pub struct MeshFitOptions {
    /// Solver options (robust loss, priors, subsample, fixed scale/rotation...).
    pub fit: FitOptions,
    /// Closest-point rounds.
    pub icp_rounds: usize,
    /// Solver iterations per round.
    pub iterations_per_round: usize,
    /// Surface samples taken from the target mesh for the target -> model direction (cap).
    pub target_samples: usize,
}

impl Default for MeshFitOptions {
    fn default() -> Self {
        MeshFitOptions {
            fit: FitOptions::default(),
            icp_rounds: 25,
            iterations_per_round: 4,
            target_samples: 3000,
        }
    }
}

/// Checks a triangle mesh: non-empty, finite coordinates, indices in range, some area.
pub fn validate_mesh(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Result<(), FitError> {
    if vertices.is_empty() {
        return Err(FitError::Input("the mesh has no vertices".into()));
    }
    if faces.is_empty() {
        return Err(FitError::Input("the mesh has no faces".into()));
    }
    if let Some(i) = vertices
        .iter()
        .position(|v| v.iter().any(|x| !x.is_finite()))
    {
        return Err(FitError::Input(format!(
            "vertex {} has a non-finite coordinate",
            i + 1
        )));
    }
    let n = vertices.len() as u32;
    if let Some(i) = faces.iter().position(|f| f.iter().any(|&x| x >= n)) {
        return Err(FitError::Input(format!(
            "face {} references a vertex outside 1..={n}",
            i + 1
        )));
    }
    let area: f64 = faces.iter().map(|f| tri_area(vertices, f)).sum();
    if area.is_nan() || area <= 0.0 {
        return Err(FitError::Input("the mesh has zero surface area".into()));
    }
    Ok(())
}

fn tri_area(v: &[[f32; 3]], f: &[u32; 3]) -> f64 {
    let p = |i: u32| Vector3::from(v[i as usize]).cast::<f64>();
    ((p(f[1]) - p(f[0])).cross(&(p(f[2]) - p(f[0])))).norm() * 0.5
}

/// Fits `model` to a triangle mesh given in any units and placement (upright: +Y up
/// unless `opts.fit.rotation` says otherwise). The result's input frame is the mesh's.
pub fn fit_mesh(
    model: &BodyModel,
    vertices: &[[f32; 3]],
    faces: &[[u32; 3]],
    opts: &MeshFitOptions,
) -> Result<FitResult, FitError> {
    validate_mesh(vertices, faces)?;
    let fm = FitModel::new(model)?;
    // Surface samples: vertices and face centroids (dense enough for closest points).
    let mut samples: Vec<[f32; 3]> = vertices.to_vec();
    for f in faces {
        let c = (0..3).map(|a| {
            (vertices[f[0] as usize][a] + vertices[f[1] as usize][a] + vertices[f[2] as usize][a])
                / 3.0
        });
        let c: Vec<f32> = c.collect();
        samples.push([c[0], c[1], c[2]]);
    }
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&samples);
    // Similarity from the extents: height ratio for s, centroids for t.
    let r0 = match opts.fit.rotation_f64()? {
        Some(r) => r,
        None => Matrix3::identity(),
    };
    let ext = |pts: &[[f32; 3]], r: &Matrix3<f64>| {
        let mut lo = Vector3::repeat(f64::MAX);
        let mut hi = Vector3::repeat(f64::MIN);
        let mut sum = Vector3::zeros();
        for p in pts {
            let q = r * Vector3::from(*p).cast::<f64>();
            lo = lo.inf(&q);
            hi = hi.sup(&q);
            sum += q;
        }
        (hi - lo, sum / pts.len() as f64)
    };
    let (e_model, c_model) = ext(&model.template, &Matrix3::identity());
    let (e_mesh, _) = ext(vertices, &r0.transpose());
    let s = match opts.fit.scale_f64()? {
        Some(s) => s,
        None => (e_mesh.y / e_model.y.max(1e-9)).max(1e-9),
    };
    let c_mesh = samples
        .iter()
        .map(|p| Vector3::from(*p).cast::<f64>())
        .sum::<Vector3<f64>>()
        / samples.len() as f64;
    let nj = fm.num_joints();
    let k = opts.fit.shapes(model.num_shapes);
    let mut st = State {
        log_s: s.ln(),
        r0,
        t: c_mesh - r0 * c_model * s,
        rots: vec![Matrix3::identity(); nj],
        beta: vec![0.0; k],
    };
    let mut so = opts.fit.solve_options(nj, s)?;
    so.iterations = opts.iterations_per_round;
    let set = VertexSet::new(
        &fm,
        fm.subsample(&vec![true; model.num_vertices()], opts.fit.subsample),
        k,
    );
    let step = (samples.len() / opts.target_samples.max(1)).max(1);
    let mut total = SolveStats {
        iterations: 0,
        converged: false,
    };
    let base_prior = so.pose_prior;
    for round in 0..opts.icp_rounds {
        // Coarse to fine: stiff pose early (closest points are poor then), relaxed later.
        so.pose_prior = base_prior.max(1e-3 * 0.5f64.powi(round as i32));
        let fr = Frame::new(&fm, &st);
        let posed: Vec<[f32; 3]> = (0..set.verts.len())
            .map(|i| {
                let p = fr.q * pose_model(&fm, &set, &fr, i) + fr.t;
                [p.x, p.y, p.z]
            })
            .collect();
        let mut corr: Vec<Corr> = posed
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let nn = tree.nearest_one::<SquaredEuclidean>(p);
                Corr {
                    slot: i as u32,
                    target: samples[nn.item as usize],
                    weight: 1.0,
                }
            })
            .collect();
        let model_tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&posed);
        for q in samples.iter().step_by(step) {
            let nn = model_tree.nearest_one::<SquaredEuclidean>(q);
            corr.push(Corr {
                slot: nn.item as u32,
                target: *q,
                weight: 1.0,
            });
        }
        let stats = solve::solve(&fm, &set, &corr, &mut st, &so);
        total.iterations += stats.iterations;
        tracing::debug!(round, iterations = stats.iterations, "icp round");
        if stats.converged && stats.iterations <= 1 && round > 12 {
            total.converged = true;
            break;
        }
    }
    let mut res = result::finish(&fm, &st, total)?;
    // Residual: distance from each fitted vertex to the nearest surface sample.
    let mut d: Vec<(f64, f64)> = res
        .vertices_input
        .iter()
        .map(|p| {
            let nn = tree.nearest_one::<SquaredEuclidean>(p);
            ((nn.distance as f64).sqrt() / res.scale as f64 * 1000.0, 1.0)
        })
        .collect();
    let (mean, med) = result::weighted_mean_median(&mut d);
    res.residual_mm = mean as f32;
    res.residual_median_mm = med as f32;
    Ok(res)
}
