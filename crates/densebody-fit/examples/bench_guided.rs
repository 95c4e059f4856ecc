//! Accuracy and time of the guided fit on synthetic scenes of the embedded model:
//! poses from the held-out DeepMimic test clips, the proxy landmark regressor, the
//! shipped pose prior.
//!
//! ```text
//! cargo run --release -p densebody-fit --example bench_guided -- [--fits 20] [--case all] \
//!     [--prior FILE] [--poses DIR]
//! ```
//! `--prior FILE`: another pose prior than the shipped one (e.g. one learned by the
//! `learn_pose_prior` example on the CMU corpus); `--poses DIR`: the test poses from
//! every `*.bvh` in DIR (every 7th frame, e.g. the corpus's held-out subjects,
//! `data/poses/cmu/test`; docs/poses.md) instead of the DeepMimic test clips.
//! Cases: `exact` (exact 2D + world), `2d` (exact 2D only), `noisy` (2 % noise, 10 %
//! pair swaps, 30 % unseen, noisy world), `dense` (noisy dense vertices + noisy
//! landmarks: the timing case), `denseonly` (the plain dense fit of the same
//! targets), `swapped` (all labels swapped, with world), `mix` (the parts named in
//! `GUIDED_MIX`, e.g. `noise,unseen,worldnoise`). Tuning overrides: `GUIDED_PRIOR`,
//! `GUIDED_BETA`, `GUIDED_WORLD`, `GUIDED_LANDMARK`, `GUIDED_CMIN`, `GUIDED_CWORLD`,
//! `GUIDED_ITER` (values), `GUIDED_NOMIRROR`, `GUIDED_NOPRIOR`, `GUIDED_CAUCHY`,
//! `GUIDED_L2`, `GUIDED_VERBOSE` (set); `GUIDED_REG=path` fits with a learned
//! landmark regressor instead of the proxy.

use densebody_body::{bvh, BodyModel, Pose};
use densebody_fit::landmark_testing::{
    landmark_scene, procrustes_mpjpe_mm, proxy_regressor, SceneSpec,
};
use densebody_fit::{fit_guided, FitModel, GuidedOptions, PosePrior};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

fn test_poses(model: &BodyModel, dir: Option<&Path>) -> Vec<Pose> {
    let files: Vec<PathBuf> = match dir {
        Some(d) => {
            let mut f: Vec<PathBuf> = std::fs::read_dir(d)
                .unwrap_or_else(|e| panic!("{}: {e}", d.display()))
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
                .collect();
            f.sort();
            assert!(!f.is_empty(), "{}: no .bvh files", d.display());
            f
        }
        None => {
            let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/poses/deepmimic");
            ["humanoid3d_run", "humanoid3d_punch", "humanoid3d_dance_b"]
                .iter()
                .map(|c| Path::new(dir).join(format!("{c}.bvh")))
                .collect()
        }
    };
    let mut out = Vec::new();
    for p in files {
        let name = p.display().to_string();
        let b = bvh::load(&p).unwrap_or_else(|e| panic!("{e}"));
        let m =
            bvh::retarget(&b, model, model.fit_rig, &[], &name).unwrap_or_else(|e| panic!("{e}"));
        out.extend(m.poses.into_iter().step_by(7));
    }
    out
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() {
    let mut fits = 20usize;
    let mut case = "all".to_string();
    let (mut prior_file, mut poses_dir) = (None::<PathBuf>, None::<PathBuf>);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--fits" => fits = args.next().and_then(|v| v.parse().ok()).unwrap_or(fits),
            "--case" => case = args.next().unwrap_or(case),
            "--prior" => prior_file = args.next().map(PathBuf::from),
            "--poses" => poses_dir = args.next().map(PathBuf::from),
            _ => {}
        }
    }
    let model = densebody_body::default_model().expect("model");
    let fm = FitModel::new(&model).expect("fit model");
    // GUIDED_REG=path: a learned regressor instead of the proxy.
    let reg = match std::env::var("GUIDED_REG") {
        Ok(p) => densebody_fit::LandmarkRegressor::load(std::path::Path::new(&p), &model)
            .expect("regressor"),
        Err(_) => proxy_regressor(&model).expect("regressor"),
    };
    let prior_path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/pose/pose_prior.safetensors"
    );
    let prior_file = prior_file.unwrap_or_else(|| PathBuf::from(prior_path));
    let prior = Arc::new(PosePrior::load(&prior_file, &fm).unwrap_or_else(|e| panic!("{e}")));
    let poses = test_poses(&model, poses_dir.as_deref());
    println!(
        "prior {}; {} test poses from {}",
        prior_file.display(),
        poses.len(),
        poses_dir
            .as_deref()
            .map_or("the DeepMimic test clips".into(), |d| d
                .display()
                .to_string())
    );
    let cases: Vec<&str> = if case == "all" {
        vec!["exact", "2d", "noisy", "swapped", "dense", "denseonly"]
    } else {
        vec![case.as_str()]
    };
    for c in cases {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let (mut times, mut pa, mut rep, mut mirrored) = (Vec::new(), Vec::new(), Vec::new(), 0);
        for i in 0..fits {
            let pose = &poses[(i * 5) % poses.len()];
            let beta: Vec<f32> = (0..model.num_shapes)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mut spec = SceneSpec {
                yaw: rng.random_range(-3.1..3.1),
                roll: rng.random_range(-0.1..0.1),
                ..Default::default()
            };
            let mix = if c == "mix" {
                std::env::var("GUIDED_MIX").unwrap_or_default()
            } else {
                String::new()
            };
            for part in mix.split(',') {
                match part {
                    "noise" => spec.noise = 0.02 * 1.7 * spec.scale / 2.0_f32.sqrt(),
                    "swaps" => spec.swap_fraction = 0.1,
                    "unseen" => spec.unseen_fraction = 0.3,
                    "worldnoise" => {
                        spec.world_noise_m = 0.06;
                        spec.world_scale = 0.9;
                    }
                    "noworld" => spec.world = false,
                    _ => {}
                }
            }
            match c {
                "2d" => spec.world = false,
                "noisy" | "dense" | "denseonly" => {
                    spec.noise = 0.02 * 1.7 * spec.scale / 2.0_f32.sqrt();
                    spec.swap_fraction = 0.1;
                    spec.unseen_fraction = 0.3;
                    spec.world_noise_m = 0.06;
                    spec.world_scale = 0.9;
                }
                "swapped" => spec.swap_all = true,
                "noisyswapped" => {
                    spec.noise = 0.02 * 1.7 * spec.scale / 2.0_f32.sqrt();
                    spec.swap_fraction = 0.1;
                    spec.unseen_fraction = 0.3;
                    spec.world_noise_m = 0.06;
                    spec.world_scale = 0.9;
                    spec.swap_all = true;
                }
                "noise" => spec.noise = 0.02 * 1.7 * spec.scale / 2.0_f32.sqrt(),
                "swaps" => spec.swap_fraction = 0.1,
                "unseen" => spec.unseen_fraction = 0.3,
                "worldnoise" => {
                    spec.world_noise_m = 0.06;
                    spec.world_scale = 0.9;
                }
                _ => {}
            }
            let scene = landmark_scene(&model, &reg, &beta, pose, &spec, i as u64).expect("scene");
            let noisy: Vec<[f32; 3]> = scene
                .vertices
                .iter()
                .map(|p| p.map(|x| x + 0.015 * spec.scale * rng.random_range(-1.0..1.0f32)))
                .collect();
            let mut opts = GuidedOptions {
                pose_prior: Some(prior.clone()),
                ..Default::default()
            };
            // Quick overrides for tuning: GUIDED_<NAME>=value.
            let env = |n: &str| {
                std::env::var(format!("GUIDED_{n}"))
                    .ok()
                    .and_then(|v| v.parse::<f32>().ok())
            };
            if let Some(v) = env("PRIOR") {
                opts.prior_weight = v;
            }
            if let Some(v) = env("BETA") {
                opts.fit.beta_prior = v;
            }
            if let Some(v) = env("WORLD") {
                opts.world_weight = v;
            }
            if let Some(v) = env("LANDMARK") {
                opts.landmark_weight = v;
            }
            if let Some(v) = env("ITER") {
                opts.fit.iterations = v as usize;
            }
            if env("NOMIRROR").is_some() {
                opts.mirrored_hypothesis = false;
            }
            if env("NOPRIOR").is_some() {
                opts.pose_prior = None;
            }
            if let Some(v) = env("CWORLD") {
                opts.compare_world_weight = v;
            }
            if let Some(v) = env("CMIN") {
                opts.min_robust_scale_m = v;
            }
            if env("CAUCHY").is_some() {
                opts.fit.robust = densebody_fit::Robust::Cauchy;
            }
            if env("L2").is_some() {
                opts.fit.robust = densebody_fit::Robust::None;
            }
            if c == "denseonly" {
                // The plain dense fit on the same targets, for comparison.
                let t = Instant::now();
                let f = densebody_fit::fit_vertices_prepared(&fm, &noisy, None, &opts.fit)
                    .expect("fit");
                times.push(t.elapsed().as_secs_f64() * 1e3);
                pa.push(procrustes_mpjpe_mm(&f.smpl24_input, &scene.smpl24, scene.scale) as f64);
                continue;
            }
            let dense = (c == "dense").then_some((noisy.as_slice(), None));
            let t = Instant::now();
            let g = fit_guided(&fm, &reg, dense, &scene.keypoints, &opts).expect("fit");
            times.push(t.elapsed().as_secs_f64() * 1e3);
            pa.push(procrustes_mpjpe_mm(&g.fit.smpl24_input, &scene.smpl24, scene.scale) as f64);
            let e: f64 = g
                .landmarks_input
                .iter()
                .zip(&scene.landmarks)
                .map(|(a, b)| ((a[0] - b[0]) as f64).hypot((a[1] - b[1]) as f64))
                .sum::<f64>()
                / 33.0
                / scene.scale as f64
                * 1000.0;
            rep.push(e);
            mirrored += g.mirrored as usize;
            if std::env::var("GUIDED_VERBOSE").is_ok() {
                println!(
                    "  fit {i}: PA {:.1} mm, 2D {:.2} mm, cost {:.3e} other {:?}, mirrored {}, its {}, conv {}, world scale {:?}",
                    pa.last().unwrap_or(&0.0),
                    e,
                    g.cost,
                    g.other_cost,
                    g.mirrored,
                    g.fit.iterations,
                    g.fit.converged,
                    g.world_scale.map(|w| w / scene.scale)
                );
            }
        }
        let mn = times.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "{c}: {fits} fits, time min {mn:.1} / median {:.1} ms; PA-MPJPE median {:.1} mm \
             (max {:.1}); 2D landmark error vs truth median {:.2} mm (max {:.2}); mirrored picked {mirrored}",
            median(&mut times),
            median(&mut pa.clone()),
            pa.iter().copied().fold(0.0, f64::max),
            median(&mut rep.clone()),
            rep.iter().copied().fold(0.0, f64::max),
        );
    }
}
