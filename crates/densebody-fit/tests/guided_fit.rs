//! The keypoint-guided fit on synthetic scenes of the embedded model: poses from the
//! held-out DeepMimic test clips, the proxy landmark regressor, the shipped pose
//! prior. Errors in model millimetres.

use densebody_body::{bvh, BodyModel, Pose};
use densebody_fit::landmark_testing::{
    landmark_scene, procrustes_mpjpe_mm, proxy_regressor, Scene, SceneSpec,
};
use densebody_fit::{
    fit_guided, FitError, FitModel, GuidedFit, GuidedOptions, Keypoints, LandmarkRegressor,
    PosePrior,
};
use nalgebra::{DMatrix, DVector, Rotation3, Vector3};
use std::path::Path;
use std::sync::{Arc, OnceLock};

struct Setup {
    model: BodyModel,
    reg: LandmarkRegressor,
    prior: Arc<PosePrior>,
    poses: Vec<Pose>,
}

fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let model = densebody_body::default_model().unwrap();
        let reg = proxy_regressor(&model).unwrap();
        let prior = {
            let fm = FitModel::new(&model).unwrap();
            let p = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../assets/pose/pose_prior.safetensors");
            Arc::new(PosePrior::load(&p, &fm).unwrap())
        };
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/poses/deepmimic");
        let mut poses = Vec::new();
        for clip in ["humanoid3d_run", "humanoid3d_punch", "humanoid3d_dance_b"] {
            let b = bvh::load(&dir.join(format!("{clip}.bvh"))).unwrap();
            let m = bvh::retarget(&b, &model, model.fit_rig, &[], clip).unwrap();
            poses.extend(m.poses.into_iter().step_by(23));
        }
        Setup {
            model,
            reg,
            prior,
            poses,
        }
    })
}

fn opts() -> GuidedOptions {
    GuidedOptions {
        pose_prior: Some(setup().prior.clone()),
        ..Default::default()
    }
}

/// Scene `i`: a test-clip pose, a shape in [-1, 1], a yaw spread over the circle.
fn scene(i: usize, spec: SceneSpec) -> Scene {
    let s = setup();
    let k = s.model.num_shapes;
    let beta: Vec<f32> = (0..k)
        .map(|j| (((i * 7 + j * 13) % 11) as f32 / 5.0 - 1.0) * 0.8)
        .collect();
    let spec = SceneSpec {
        yaw: -3.0 + 1.37 * i as f32 % 6.0,
        roll: 0.05 * ((i % 3) as f32 - 1.0),
        ..spec
    };
    landmark_scene(
        &s.model,
        &s.reg,
        &beta,
        &s.poses[(i * 5) % s.poses.len()],
        &spec,
        i as u64,
    )
    .unwrap()
}

fn fit(sc: &Scene, dense: Option<&[[f32; 3]]>, o: &GuidedOptions) -> Result<GuidedFit, FitError> {
    let s = setup();
    let fm = FitModel::new(&s.model).unwrap();
    fit_guided(&fm, &s.reg, dense.map(|d| (d, None)), &sc.keypoints, o)
}

/// Median 2D distance (mm) of the fitted landmarks to the truth's, over `which`.
fn landmark_error_mm(g: &GuidedFit, sc: &Scene, which: &[usize]) -> f32 {
    let mut d: Vec<f32> = which
        .iter()
        .map(|&l| {
            let (a, b) = (g.landmarks_input[l], sc.landmarks[l]);
            (a[0] - b[0]).hypot(a[1] - b[1]) / sc.scale * 1000.0
        })
        .collect();
    d.sort_by(|a, b| a.total_cmp(b));
    d[d.len() / 2]
}

/// Angle between the fitted and the true body orientation (input frame), radians.
fn orientation_error(g: &GuidedFit, sc: &Scene) -> f64 {
    let r_fit = Rotation3::new(Vector3::from(g.fit.global_orient_input()).cast::<f64>());
    let r = nalgebra::Matrix3::from_fn(|i, j| sc.rotation[i][j] as f64);
    let root = Rotation3::new(Vector3::from(sc.pose.rotations[0]).cast::<f64>());
    r_fit.angle_to(&(Rotation3::from_matrix_unchecked(r) * root))
}

const ALL: [usize; 33] = {
    let mut a = [0; 33];
    let mut i = 0;
    while i < 33 {
        a[i] = i;
        i += 1;
    }
    a
};

/// Exact 2D and world landmarks, no dense targets: the 2D landmarks reproject within
/// a few millimetres and the joints are right after Procrustes.
#[test]
fn exact_keypoints_give_the_pose() {
    for i in 0..6 {
        let sc = scene(i, SceneSpec::default());
        let g = fit(&sc, None, &opts()).unwrap();
        let rep = landmark_error_mm(&g, &sc, &ALL);
        let pa = procrustes_mpjpe_mm(&g.fit.smpl24_input, &sc.smpl24, sc.scale);
        let oe = orientation_error(&g, &sc);
        assert!(oe < 0.3, "scene {i}: orientation off by {oe} rad");
        println!(
            "scene {i}: 2D {rep:.2} mm, PA-MPJPE {pa:.1} mm, cost {:.2e} / {:?}",
            g.cost, g.other_cost
        );
        assert!(!g.mirrored, "scene {i}");
        assert!(rep < 6.0, "scene {i}: 2D landmark error {rep} mm");
        assert!(pa < 30.0, "scene {i}: PA-MPJPE {pa} mm");
        assert!(
            g.fit.residual_median_mm < 6.0,
            "scene {i}: {}",
            g.fit.residual_median_mm
        );
        assert!(g.world_scale.is_some() && g.prior_component.is_some());
    }
}

/// Exact 2D only: the 2D fit is as good (depth is the prior's guess), and the
/// mirrored labelling, which 2D cannot tell apart, is not tried.
#[test]
fn exact_2d_alone_reprojects() {
    for i in 6..10 {
        let sc = scene(
            i,
            SceneSpec {
                world: false,
                ..Default::default()
            },
        );
        let g = fit(&sc, None, &opts()).unwrap();
        let rep = landmark_error_mm(&g, &sc, &ALL);
        let pa = procrustes_mpjpe_mm(&g.fit.smpl24_input, &sc.smpl24, sc.scale);
        println!("scene {i}: 2D {rep:.2} mm, PA-MPJPE {pa:.1} mm");
        assert!(rep < 6.0, "scene {i}: 2D landmark error {rep} mm");
        // Depth is ambiguous: only gross failures (a turned body, > 300 mm) fail.
        assert!(pa < 160.0, "scene {i}: PA-MPJPE {pa} mm");
        assert!(g.other_cost.is_none() && !g.mirrored);
    }
}

/// The conditional mean of the prior's component `k` over joints `hidden` given the
/// other joints at `theta` (precision form: mu_a - L_aa^-1 L_ab (theta_b - mu_b)).
fn conditional_mean(
    p: &PosePrior,
    k: usize,
    theta: &DVector<f64>,
    hidden: &[usize],
) -> DVector<f64> {
    let d = theta.len();
    let a: Vec<usize> = hidden.iter().flat_map(|&b| 3 * b..3 * b + 3).collect();
    let b: Vec<usize> = (0..d).filter(|i| !a.contains(i)).collect();
    let lam = p.precision(k);
    let mu = p.mean(k);
    let laa = DMatrix::from_fn(a.len(), a.len(), |i, j| lam[(a[i], a[j])]);
    let lab = DMatrix::from_fn(a.len(), b.len(), |i, j| lam[(a[i], b[j])]);
    let db = DVector::from_fn(b.len(), |i, _| theta[b[i]] - mu[b[i]]);
    let mua = DVector::from_fn(a.len(), |i, _| mu[a[i]]);
    mua - laa.lu().solve(&(lab * db)).unwrap()
}

/// A limb nobody sees (the left forearm and hand: elbow, wrist and hand landmarks at
/// confidence 0, coordinates NaN) ends at the prior's most likely pose given the
/// rest, while the seen landmarks still fit.
#[test]
fn unseen_limb_ends_near_the_prior() {
    let s = setup();
    let rig = &s.model.rigs[s.model.fit_rig];
    let names: Vec<String> = s.prior.joint_names().to_vec();
    let hidden_joints = ["lowerarm01.L", "lowerarm02.L", "wrist.L", "knuckles.L"];
    let hidden: Vec<usize> = hidden_joints
        .iter()
        .map(|n| names.iter().position(|m| m == n).unwrap())
        .collect();
    let unseen = vec![13, 15, 17, 19, 21];
    let seen: Vec<usize> = (0..33).filter(|l| !unseen.contains(l)).collect();
    let mut offs = Vec::new();
    for i in [1, 4, 7] {
        let sc = scene(
            i,
            SceneSpec {
                unseen: unseen.clone(),
                ..Default::default()
            },
        );
        let g = fit(&sc, None, &opts()).unwrap();
        let theta = DVector::from_iterator(
            3 * names.len(),
            names.iter().flat_map(|n| {
                let j = rig.joint_names.iter().position(|m| m == n).unwrap();
                g.fit.theta[j].map(|x| x as f64)
            }),
        );
        let k = g.prior_component.unwrap();
        let cm = conditional_mean(&s.prior, k, &theta, &hidden);
        let mut worst = 0.0f64;
        for (h, &b) in hidden.iter().enumerate() {
            let got = Rotation3::new(Vector3::new(
                theta[3 * b],
                theta[3 * b + 1],
                theta[3 * b + 2],
            ));
            let want = Rotation3::new(Vector3::new(cm[3 * h], cm[3 * h + 1], cm[3 * h + 2]));
            worst = worst.max(got.angle_to(&want));
        }
        let rep = landmark_error_mm(&g, &sc, &seen);
        println!("scene {i}: hidden joints {worst:.4} rad from the prior's conditional mean, seen 2D {rep:.2} mm");
        assert!(worst < 0.01, "scene {i}: {worst} rad");
        assert!(rep < 8.0, "scene {i}: seen 2D landmark error {rep} mm");
        let truth: Vec<f64> = hidden_joints
            .iter()
            .flat_map(|n| {
                let j = rig.joint_names.iter().position(|m| m == n).unwrap();
                sc.pose.rotations[j].map(|x| x as f64)
            })
            .collect();
        let off = truth
            .iter()
            .zip(cm.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        offs.push(off);
    }
    // The truth's forearm is mostly not the prior's guess: the test is not vacuous.
    assert!(offs.iter().filter(|&&o| o > 0.05).count() >= 2, "{offs:?}");
}

/// All labels swapped (front/back confusion): the mirrored hypothesis wins, with
/// world landmarks and with dense targets; unswapped input keeps its labels.
#[test]
fn mirrored_labelling_wins_on_a_swapped_input() {
    for i in [2, 5, 8] {
        let sc = scene(
            i,
            SceneSpec {
                swap_all: true,
                ..Default::default()
            },
        );
        let g = fit(&sc, None, &opts()).unwrap();
        let pa = procrustes_mpjpe_mm(&g.fit.smpl24_input, &sc.smpl24, sc.scale);
        println!(
            "scene {i}: mirrored {}, cost {:.2e} vs {:?}, PA {pa:.1} mm",
            g.mirrored, g.cost, g.other_cost
        );
        assert!(
            g.mirrored,
            "scene {i}: {:.3e} vs {:?}",
            g.cost, g.other_cost
        );
        assert!(pa < 30.0, "scene {i}: PA-MPJPE {pa} mm");
        assert!(landmark_error_mm(&g, &sc, &ALL) < 6.0);
        // With dense targets (no world landmarks) the dense term decides.
        let sd = scene(
            i,
            SceneSpec {
                swap_all: true,
                world: false,
                ..Default::default()
            },
        );
        let g = fit(&sd, Some(&sd.vertices), &opts()).unwrap();
        assert!(g.mirrored, "scene {i} with dense targets");
        assert!(g.fit.residual_mm < 5.0, "scene {i}: {}", g.fit.residual_mm);
        let plain = scene(i, SceneSpec::default());
        let g = fit(&plain, Some(&plain.vertices), &opts()).unwrap();
        assert!(!g.mirrored, "scene {i}: unswapped input relabelled");
    }
}

/// Realistic keypoints: 2 % of the height 2D noise, two limb labels wrong,
/// 30 % unseen, noisy world landmarks at a wrong scale: the seen landmarks fit to
/// about the noise, and dense targets pull the joints close.
#[test]
fn noisy_keypoints_fit_robustly() {
    // Two limb landmarks per scene reported at their partner's place (elbow, wrist,
    // knee, ankle, hand, foot).
    let limbs = [13, 15, 25, 27, 19, 31];
    let spec = |sc: f32, i: usize| SceneSpec {
        noise: 0.02 * 1.7 * sc / 2.0f32.sqrt(),
        duplicate: vec![limbs[i % 6], limbs[(i + 3) % 6]],
        unseen_fraction: 0.3,
        world_noise_m: 0.06,
        world_scale: 0.9,
        ..Default::default()
    };
    let mut pas = Vec::new();
    for i in 0..6 {
        let sc = scene(i, spec(0.9, i));
        let g = fit(&sc, None, &opts()).unwrap();
        let pa = procrustes_mpjpe_mm(&g.fit.smpl24_input, &sc.smpl24, sc.scale);
        // Robust: half the seen landmarks fit to within ~the noise.
        let rep = g.reprojection_median / sc.scale * 1000.0;
        println!(
            "scene {i}: PA {pa:.1} mm, seen 2D median {rep:.1} mm, mirrored {}",
            g.mirrored
        );
        assert!(rep < 45.0, "scene {i}: {rep} mm");
        assert!(!g.mirrored, "scene {i}");
        pas.push(pa);
        // Dense targets with 15 mm noise on top of the same keypoints.
        let noisy: Vec<[f32; 3]> = sc
            .vertices
            .iter()
            .enumerate()
            .map(|(v, p)| {
                p.map(|x| x + 0.015 * sc.scale * (((v * 7919 + i) % 201) as f32 / 100.0 - 1.0))
            })
            .collect();
        let g = fit(&sc, Some(&noisy), &opts()).unwrap();
        let pa = procrustes_mpjpe_mm(&g.fit.smpl24_input, &sc.smpl24, sc.scale);
        assert!(pa < 15.0, "scene {i} with dense: PA-MPJPE {pa} mm");
    }
    pas.sort_by(|a, b| a.total_cmp(b));
    assert!(pas[pas.len() / 2] < 130.0, "median PA-MPJPE {pas:?}");
}

/// NaN / inf / wrong-sized inputs are input errors, never panics or NaN results.
#[test]
fn bad_inputs_are_input_errors() {
    let good = scene(3, SceneSpec::default());
    let is_input = |r: Result<GuidedFit, FitError>, what: &str| match r {
        Err(FitError::Input(_)) => {}
        Err(e) => panic!("{what}: wrong error {e}"),
        Ok(g) => panic!("{what}: fitted ({:?})", g.fit.residual_mm),
    };
    let with = |f: &dyn Fn(&mut Keypoints)| {
        let mut sc = good.clone();
        f(&mut sc.keypoints);
        fit(&sc, None, &opts())
    };
    is_input(with(&|k| k.points_2d[5] = [f32::NAN, 0.0]), "NaN 2D");
    is_input(with(&|k| k.points_2d[5] = [0.0, f32::INFINITY]), "inf 2D");
    is_input(with(&|k| k.confidence[3] = f32::NAN), "NaN confidence");
    is_input(with(&|k| k.confidence[3] = -0.5), "negative confidence");
    is_input(with(&|k| k.points_2d.truncate(30)), "30 landmarks");
    is_input(with(&|k| k.confidence.push(1.0)), "34 confidences");
    is_input(
        with(&|k| k.world.as_mut().unwrap()[7] = [0.0, f32::NAN, 0.0]),
        "NaN world",
    );
    is_input(
        with(&|k| k.world.as_mut().unwrap().pop().map(|_| ()).unwrap_or(())),
        "32 world",
    );
    is_input(
        with(&|k| {
            for c in k.confidence.iter_mut().skip(3) {
                *c = 0.0;
            }
        }),
        "3 seen",
    );
    is_input(
        with(&|k| k.world_gain = Some(vec![1.0; 32])),
        "32 world gains",
    );
    is_input(
        with(&|k| {
            let mut g = vec![1.0; 33];
            g[4] = -2.0;
            k.world_gain = Some(g);
        }),
        "negative world gain",
    );
    is_input(
        with(&|k| {
            let mut g = vec![1.0; 33];
            g[4] = f32::NAN;
            k.world_gain = Some(g);
        }),
        "NaN world gain",
    );
    let mut bad_dense = good.vertices.clone();
    bad_dense[10] = [f32::NAN, 0.0, 0.0];
    is_input(fit(&good, Some(&bad_dense), &opts()), "NaN dense target");
    is_input(
        fit(&good, Some(&good.vertices[1..]), &opts()),
        "short dense targets",
    );
    for o in [
        GuidedOptions {
            landmark_weight: f32::NAN,
            ..opts()
        },
        GuidedOptions {
            prior_weight: -1.0,
            ..opts()
        },
        GuidedOptions {
            min_robust_scale_m: 0.0,
            ..opts()
        },
    ] {
        is_input(fit(&good, None, &o), "bad option");
    }
    // Unseen landmarks may be NaN: the fit goes on, and its result is finite.
    let g = with(&|k| {
        k.confidence[9] = 0.0;
        k.points_2d[9] = [f32::NAN; 2];
        k.world.as_mut().unwrap()[9] = [f32::INFINITY; 3];
    })
    .unwrap();
    assert!(g.fit.vertices_input.iter().flatten().all(|x| x.is_finite()));
    assert!(g.landmarks_input.iter().flatten().all(|x| x.is_finite()));
}

/// A regressor made for another model is refused.
#[test]
fn regressor_must_match_the_model() {
    let s = setup();
    let other = densebody_fit::synthetic::synthetic_humanoid(&Default::default());
    let reg = proxy_regressor(&other).unwrap();
    let fm = FitModel::new(&s.model).unwrap();
    let sc = scene(0, SceneSpec::default());
    match fit_guided(&fm, &reg, None, &sc.keypoints, &opts()) {
        Err(FitError::Model(m)) => assert!(m.contains("synthetic-humanoid"), "{m}"),
        r => panic!("{:?}", r.map(|g| g.cost)),
    }
}

/// A leg outside the photo: no dense targets on it, its 2D landmarks weakly held
/// (confidence 0.3, as the pipeline holds the landmark model's guesses past the
/// frame). The world landmarks are then the only evidence of its depth, and their
/// gain decides whether the fit follows them: at 30 (the pipeline's) the knee and
/// ankle land far nearer the truth than at 1, where the prior's straight leg wins,
/// and the seen body's fit to the dense targets stays as good. Scenes 12 and 21
/// bend the knee 90 degrees (sideways, backwards), which the solve reaches only
/// because a world-led limb starts turned to the world landmarks.
#[test]
fn world_gain_gives_a_limb_without_dense_targets_its_depth() {
    let s = setup();
    let fm = FitModel::new(&s.model).unwrap();
    // SMPL-24 joints: left hip 1, left knee 4, left ankle 7.
    let below = fm.vertices_below(&[1]).unwrap();
    let dense_conf: Vec<f32> = below.iter().map(|&b| if b { 0.0 } else { 1.0 }).collect();
    let leg = [25usize, 27, 29, 31];
    let (mut err1, mut err30, mut err_long) = (Vec::new(), Vec::new(), Vec::new());
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    for i in 0..24 {
        let mut sc = scene(i, SceneSpec::default());
        for &l in &leg {
            sc.keypoints.confidence[l] = 0.3;
        }
        let fit_with = |gain: f32| {
            let mut kp = sc.keypoints.clone();
            let mut g = vec![1.0; 33];
            for &l in &leg {
                g[l] = gain;
            }
            kp.world_gain = Some(g);
            let o = GuidedOptions {
                dense_weight: 0.2,
                landmark_weight: 1.0,
                ..opts()
            };
            fit_guided(
                &fm,
                &s.reg,
                Some((&sc.vertices, Some(&dense_conf))),
                &kp,
                &o,
            )
            .unwrap()
        };
        // Knee and ankle relative to the hip, model millimetres.
        let leg_error = |g: &GuidedFit| -> f32 {
            let rel = |p: &[[f32; 3]], j: usize| Vector3::from(p[j]) - Vector3::from(p[1]);
            [4usize, 7]
                .iter()
                .map(|&j| {
                    (rel(&g.fit.smpl24_input, j) - rel(&sc.smpl24, j)).norm() / sc.scale * 1000.0
                })
                .sum::<f32>()
                / 2.0
        };
        let (g1, g30) = (fit_with(1.0), fit_with(30.0));
        let (e1, e30) = (leg_error(&g1), leg_error(&g30));
        println!(
            "scene {i}: leg {e1:.1} mm at gain 1, {e30:.1} mm at gain 30; dense residual {:.1} / {:.1} mm",
            g1.fit.residual_mm, g30.fit.residual_mm
        );
        assert!(
            g30.fit.residual_mm < g1.fit.residual_mm + 3.0,
            "scene {i}: the seen body's fit got worse ({} -> {} mm)",
            g1.fit.residual_mm,
            g30.fit.residual_mm
        );
        err1.push(e1);
        err30.push(e30);
        // World landmarks of other proportions (the leg 30 % longer from the
        // hip, directions kept): only directions lead, so the leg and the seen
        // body fit as well as before.
        let mut sc_long = sc.clone();
        if let Some(w) = sc_long.keypoints.world.as_mut() {
            let hip = Vector3::from(w[23]);
            for &l in &leg {
                w[l] = (hip + (Vector3::from(w[l]) - hip) * 1.3).into();
            }
        }
        let mut kp = sc_long.keypoints.clone();
        let mut g = vec![1.0; 33];
        for &l in &leg {
            g[l] = 30.0;
        }
        kp.world_gain = Some(g);
        let o = GuidedOptions {
            dense_weight: 0.2,
            landmark_weight: 1.0,
            ..opts()
        };
        let gl = fit_guided(
            &fm,
            &s.reg,
            Some((&sc.vertices, Some(&dense_conf))),
            &kp,
            &o,
        )
        .unwrap();
        let el = leg_error(&gl);
        println!(
            "  longer world leg: leg {el:.1} mm, dense residual {:.1} mm",
            gl.fit.residual_mm
        );
        err_long.push(el);
        assert!(
            gl.fit.residual_mm < g30.fit.residual_mm + 3.0,
            "scene {i}: the longer world leg reshaped the body ({} -> {} mm)",
            g30.fit.residual_mm,
            gl.fit.residual_mm
        );
    }
    assert!(mean(&err_long) < 15.0, "longer world leg: {err_long:?}");
    let (m1, m30) = (mean(&err1), mean(&err30));
    assert!(m30 < 15.0, "gain 30: the leg is {m30} mm off ({err30:?})");
    let worst = err30.iter().copied().fold(0.0, f32::max);
    assert!(worst < 40.0, "gain 30: a leg {worst} mm off ({err30:?})");
    assert!(
        m30 < 0.5 * m1,
        "gain 30 ({m30} mm) against gain 1 ({m1} mm)"
    );
}
