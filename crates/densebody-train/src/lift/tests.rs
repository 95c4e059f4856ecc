use super::*;
use densebody_fit::landmark_testing::procrustes_mpjpe_mm;
use std::path::PathBuf;
use std::sync::Arc;

fn assets() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets")
}

struct Kit {
    model: BodyModel,
}

impl Kit {
    fn new() -> Kit {
        Kit {
            model: densebody_body::default_model().expect("embedded model"),
        }
    }
}

fn with_lifter<T>(kit: &Kit, opts: LiftOptions, f: impl FnOnce(&Lifter) -> T) -> T {
    let fm = FitModel::new(&kit.model).expect("fit model");
    let reg = LandmarkRegressor::load(
        &assets().join("pose/landmark_regressor.safetensors"),
        &kit.model,
    )
    .expect("regressor");
    let prior = Arc::new(
        densebody_fit::PosePrior::load(&assets().join("pose/pose_prior.safetensors"), &fm)
            .expect("prior"),
    );
    let fit = GuidedOptions {
        pose_prior: Some(prior),
        ..GuidedOptions::default()
    };
    let lifter = Lifter::new(&kit.model, &fm, &reg, fit, opts).expect("lifter");
    f(&lifter)
}

/// A pose of a shipped DeepMimic test clip on the fitting rig.
fn clip_pose(model: &BodyModel, clip: &str, frame: usize) -> Pose {
    let path = assets().join(format!("poses/deepmimic/{clip}.bvh"));
    let b = densebody_body::bvh::load(&path).expect("clip");
    let m = densebody_body::bvh::retarget(&b, model, model.fit_rig, &[], clip).expect("retarget");
    m.poses[frame % m.poses.len()].clone()
}

/// The COCO labels of `pose` seen by an upright orthographic camera in front of the
/// body, in a photo of shape `aspect`, and the 3D landmarks (model frame) behind them.
fn coco_of(
    model: &BodyModel,
    reg: &LandmarkRegressor,
    pose: &Pose,
    aspect: f32,
) -> (CocoPerson, Vec<[f32; 3]>) {
    let posed = model
        .pose(model.fit_rig, &vec![0.0; model.num_shapes], pose)
        .expect("pose");
    let lm = reg.apply(&posed.vertices);
    let pick: Vec<[f32; 3]> = COCO_TO_LANDMARK.iter().map(|&l| lm[l]).collect();
    let (lo, hi) = pick.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
        (lo.min(-p[1]), hi.max(-p[1]))
    });
    let k = 0.6 / (hi - lo);
    let cx = pick.iter().map(|p| p[0]).sum::<f32>() / pick.len() as f32;
    let mut person = CocoPerson {
        points: [[0.0; 2]; COCO_JOINTS],
        labelled: [true; COCO_JOINTS],
    };
    for (j, p) in pick.iter().enumerate() {
        let (u, v) = (aspect / 2.0 + (p[0] - cx) * k, 0.2 + (-p[1] - lo) * k);
        person.points[j] = [u / aspect, v];
    }
    (person, pick)
}

fn label_line(p: &CocoPerson) -> String {
    let mut s = String::from("0 0.5 0.5 0.3 0.6");
    for j in 0..COCO_JOINTS {
        let v = if p.labelled[j] { 2 } else { 0 };
        s += &format!(" {} {} {v}", p.points[j][0], p.points[j][1]);
    }
    s
}

#[test]
fn labels_parse_and_bad_lines_name_the_file_and_line() {
    let path = Path::new("labels/000001.txt");
    let mut p = CocoPerson {
        points: [[0.5, 0.5]; COCO_JOINTS],
        labelled: [true; COCO_JOINTS],
    };
    p.labelled[3] = false;
    p.points[3] = [0.0, 0.0];
    let text = format!("{}\n\n{}\n", label_line(&p), label_line(&p));
    let people = parse_labels(&text, path).expect("parses");
    assert_eq!(people.len(), 2);
    assert_eq!(people[0], p);
    assert_eq!(people[0].num_labelled(), 16);

    let good = label_line(&p);
    for (bad, needle) in [
        (good.replacen("0 0.5", "x 0.5", 1), "not a number"),
        (good.replacen("0 0.5", "2 0.5", 1), "class 2"),
        (format!("{good} 1"), "57 values"),
        (good.replacen(" 2", " 3", 1), "visibility 3"),
        (
            good.replacen("0.5 0.5 2", "1.5 0.5 2", 1),
            "outside the image",
        ),
        (good.replacen("0.5 0.5 2", "NaN 0.5 2", 1), "not finite"),
    ] {
        let text = format!("{good}\n{bad}\n");
        let e = parse_labels(&text, path).expect_err(needle).to_string();
        assert!(
            e.contains("labels/000001.txt:2") && e.contains(needle),
            "{e}"
        );
    }
}

#[test]
fn options_out_of_range_are_refused() {
    for o in [
        LiftOptions {
            aspects: vec![],
            ..LiftOptions::default()
        },
        LiftOptions {
            aspects: vec![0.0],
            ..LiftOptions::default()
        },
        LiftOptions {
            min_labelled: 2,
            ..LiftOptions::default()
        },
        LiftOptions {
            max_residual_mm: f32::NAN,
            ..LiftOptions::default()
        },
        LiftOptions {
            max_hyperextension_deg: -1.0,
            ..LiftOptions::default()
        },
    ] {
        assert!(matches!(o.validate(), Err(TrainError::Options(_))), "{o:?}");
    }
    assert!(LiftOptions::default().validate().is_ok());
}

#[test]
fn knees_and_elbows_bent_backwards_are_told_from_natural_bends() {
    let kit = Kit::new();
    let model = &kit.model;
    let rig = model.fit_rig;
    let limbs = Limbs::new(model, rig).expect("limbs");
    let names = &model.rigs[rig].joint_names;
    let at = |n: &str| names.iter().position(|j| j == n).expect(n);
    let rest = Pose::rest(names.len());
    assert_eq!(
        limbs.worst_hyperextension_deg(model, rig, &rest).unwrap(),
        0.0
    );
    for (joint, end) in [("lowerleg01.L", "foot.L"), ("lowerarm01.R", "wrist.R")] {
        let (b, c) = (at(joint), at(end));
        let i = limbs.chains.iter().position(|ch| ch.1 == b).expect("chain");
        let front = limbs.chains[i].3;
        // The rest pose bends the elbows forwards by about 45 degrees and the knees
        // by a few: 0.8 rad more is natural, 1.6 rad the other way is not.
        for (sign, angle) in [(1.0f32, 0.8f32), (-1.0, 1.6)] {
            let mut pose = rest.clone();
            let a = limbs.axes[i] * (angle * sign);
            pose.rotations[b] = [a.x, a.y, a.z];
            let posed = model
                .pose(rig, &vec![0.0; model.num_shapes], &pose)
                .unwrap();
            // Natural (sign +1): the shin goes back, the forearm forward.
            let dz = posed.joints[c][2] - posed.joints[b][2];
            let natural = if front { dz > 0.0 } else { dz < 0.0 };
            assert_eq!(natural, sign > 0.0, "{joint} sign {sign}: dz {dz}");
            let worst = limbs.worst_hyperextension_deg(model, rig, &pose).unwrap();
            if natural {
                assert_eq!(worst, 0.0, "{joint}");
            } else {
                // Measured on the bones' lines, from straight.
                assert!((35.0..=90.0).contains(&worst), "{joint}: {worst}");
            }
        }
    }
}

#[test]
fn people_missing_torso_joints_or_most_joints_are_not_lifted() {
    let kit = Kit::new();
    with_lifter(&kit, LiftOptions::default(), |lifter| {
        let mut p = CocoPerson {
            points: [[0.5, 0.5]; COCO_JOINTS],
            labelled: [true; COCO_JOINTS],
        };
        p.labelled[11] = false;
        assert_eq!(lifter.usable(&p), Err(Reject::NoTorso));
        let mut q = p.clone();
        q.labelled = [false; COCO_JOINTS];
        for j in COCO_TORSO {
            q.labelled[j] = true;
        }
        assert_eq!(lifter.usable(&q), Err(Reject::FewJoints));
        assert_eq!(
            lifter.lift_photo(&[p, q]),
            vec![Err(Reject::NoTorso), Err(Reject::FewJoints)]
        );
        assert!(lifter.lift_photo(&[]).is_empty());
    });
}

#[test]
fn a_labelled_pose_lifts_close_to_the_truth_and_bent_backwards_labels_are_refused() {
    let kit = Kit::new();
    let model = &kit.model;
    with_lifter(&kit, LiftOptions::default(), |lifter| {
        let mut errs = Vec::new();
        for (clip, frame) in [
            ("humanoid3d_run", 10),
            ("humanoid3d_punch", 20),
            ("humanoid3d_dance_b", 40),
        ] {
            let truth = clip_pose(model, clip, frame);
            let (person, truth_pts) = coco_of(model, lifter.reg, &truth, 4.0 / 3.0);
            let out = lifter.lift_photo(std::slice::from_ref(&person));
            let lifted = out[0].as_ref().unwrap_or_else(|e| panic!("{clip}: {e:?}"));
            assert!(lifted.residual_mm < 30.0, "{clip}: {}", lifted.residual_mm);
            assert_eq!(lifted.aspect, 4.0 / 3.0, "{clip}");
            let pose = Pose {
                rotations: lifted.rotations.clone(),
                translation: [0.0; 3],
            };
            let (seen, _) = coco_of(model, lifter.reg, &pose, 4.0 / 3.0);
            // The lifted pose, seen by the same camera, shows the same 2D pose.
            for j in 0..COCO_JOINTS {
                let d = ((seen.points[j][0] - person.points[j][0]) * 4.0 / 3.0)
                    .hypot(seen.points[j][1] - person.points[j][1]);
                assert!(d < 0.05, "{clip} joint {j}: {d}");
            }
            let posed = model
                .pose(model.fit_rig, &vec![0.0; model.num_shapes], &pose)
                .unwrap();
            let lm = lifter.reg.apply(&posed.vertices);
            let got: Vec<[f32; 3]> = COCO_TO_LANDMARK.iter().map(|&l| lm[l]).collect();
            errs.push(procrustes_mpjpe_mm(&got, &truth_pts, 1.0));
        }
        let mean = errs.iter().sum::<f32>() / errs.len() as f32;
        assert!(mean < 90.0, "PA-MPJPE of the lifts {errs:?}");

        // Labels of a knee bent far backwards cannot be lifted as they are.
        let mut bent = Pose::rest(model.rigs[model.fit_rig].joint_names.len());
        let names = &model.rigs[model.fit_rig].joint_names;
        let knee = names.iter().position(|j| j == "lowerleg01.L").unwrap();
        let hip = names.iter().position(|j| j == "upperleg01.L").unwrap();
        bent.rotations[hip] = [-1.2, 0.0, 0.0];
        bent.rotations[knee] = [-1.2, 0.0, 0.0];
        let limbs = Limbs::new(model, model.fit_rig).unwrap();
        assert!(
            limbs
                .worst_hyperextension_deg(model, model.fit_rig, &bent)
                .unwrap()
                > 45.0
        );
        let strict = LiftOptions {
            max_residual_mm: 0.0,
            ..LiftOptions::default()
        };
        let (person, _) = coco_of(model, lifter.reg, &bent, 4.0 / 3.0);
        let judged = Lifter::new(model, lifter.fm, lifter.reg, lifter.fit.clone(), strict)
            .unwrap()
            .lift_photo(&[person]);
        assert_eq!(judged, vec![Err(Reject::Reprojection)]);
    });
}

#[test]
fn label_folders_become_a_pose_corpus_that_synth_reads_and_runs_resume() {
    let kit = Kit::new();
    let model = &kit.model;
    let tmp = std::env::temp_dir().join(format!("densebody_lift_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let labels = tmp.join("labels");
    std::fs::create_dir_all(labels.join("train2017")).unwrap();
    std::fs::create_dir_all(labels.join("val2017")).unwrap();
    let out = tmp.join("coco");
    with_lifter(&kit, LiftOptions::default(), |lifter| {
        let (a, _) = coco_of(
            model,
            lifter.reg,
            &clip_pose(model, "humanoid3d_run", 5),
            4.0 / 3.0,
        );
        let (b, _) = coco_of(
            model,
            lifter.reg,
            &clip_pose(model, "humanoid3d_walk", 3),
            4.0 / 3.0,
        );
        let mut few = a.clone();
        few.labelled = [false; COCO_JOINTS];
        std::fs::write(
            labels.join("train2017/1.txt"),
            format!("{}\n{}\n", label_line(&a), label_line(&few)),
        )
        .unwrap();
        std::fs::write(labels.join("train2017/2.txt"), label_line(&b)).unwrap();
        std::fs::write(labels.join("val2017/3.txt"), label_line(&a)).unwrap();
        std::fs::write(labels.join("val2017/notes.md"), "not a label file").unwrap();

        let s = lift_labels(lifter, &labels, &out, None, &|_, _| {}).expect("lift");
        assert_eq!(s.parts_computed, 2);
        let train = &s.splits["train"];
        assert_eq!((train.photos, train.people, train.kept), (2, 3, 2));
        assert_eq!(train.rejected.get("few_joints"), Some(&1));
        assert_eq!(s.splits["val"].kept, 1);
        assert!(out.join("NOTICE.txt").is_file());
        let clips = densebody_synth::clips::load_corpus(&out, model, densebody_synth::Split::Train)
            .expect("corpus");
        assert_eq!(clips.iter().map(|c| c.frames.len()).sum::<usize>(), 2);
        assert!(!tmp.join("coco.tmp").exists());

        // A second run reuses the parts and writes the same corpus.
        let again = lift_labels(lifter, &labels, &out, None, &|_, _| {}).expect("resume");
        assert_eq!((again.parts_reused, again.parts_computed), (2, 0));
        assert_eq!(again.splits, s.splits);

        // Parts made with other options are refused, naming the folder.
        let other = LiftOptions {
            min_labelled: 10,
            ..LiftOptions::default()
        };
        let l2 = Lifter::new(model, lifter.fm, lifter.reg, lifter.fit.clone(), other).unwrap();
        let e = lift_labels(&l2, &labels, &out, None, &|_, _| {})
            .expect_err("options differ")
            .to_string();
        assert!(
            e.contains("coco.parts") && e.contains("other options"),
            "{e}"
        );
        // So are parts made with another pose prior (here none), the options alike.
        let unguided = GuidedOptions {
            pose_prior: None,
            ..lifter.fit.clone()
        };
        let l3 = Lifter::new(
            model,
            lifter.fm,
            lifter.reg,
            unguided,
            LiftOptions::default(),
        )
        .unwrap();
        assert_eq!(l3.prior_source(), "none");
        assert_ne!(lifter.prior_source(), "none");
        let e = lift_labels(&l3, &labels, &out, None, &|_, _| {})
            .expect_err("prior differs")
            .to_string();
        assert!(e.contains("another pose prior"), "{e}");

        // A broken label file fails the run, naming it; the corpus stays as it was.
        std::fs::remove_dir_all(corpus::parts_dir(&out)).unwrap();
        std::fs::write(labels.join("train2017/2.txt"), "0 0.5 0.5\n").unwrap();
        let e = lift_labels(lifter, &labels, &out, None, &|_, _| {})
            .expect_err("bad file")
            .to_string();
        assert!(e.contains("2.txt:1"), "{e}");
        assert!(out.join("manifest.json").is_file());

        let empty = tmp.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let e = lift_labels(lifter, &empty, &out, None, &|_, _| {})
            .expect_err("no labels")
            .to_string();
        assert!(e.contains("no COCO label files"), "{e}");
    });
    let _ = std::fs::remove_dir_all(&tmp);
}
