use super::*;

fn skeleton() -> [[f64; 3]; 12] {
    // A person 4 m in front of the camera, 0.5 m to its right, arms forward.
    let body = [
        [0.2, -0.5, 0.0],
        [-0.2, -0.5, 0.0],
        [0.25, -0.25, -0.2],
        [-0.25, -0.25, -0.2],
        [0.25, -0.2, -0.45],
        [-0.25, -0.2, -0.45],
        [0.1, 0.0, 0.0],
        [-0.1, 0.0, 0.0],
        [0.1, 0.45, 0.05],
        [-0.12, 0.42, -0.1],
        [0.1, 0.85, 0.1],
        [-0.12, 0.8, 0.05],
    ];
    body.map(|p| [p[0] + 0.5, p[1], p[2] + 4.0])
}

#[test]
fn the_truth_against_itself_scores_zero_and_flat_scores_its_depth() {
    let t = truth_in_view(&skeleton());
    let e = joint_errors(&t, &t);
    assert!(e.mpjpe_mm < 1e-3 && e.pa_mpjpe_mm < 1e-2, "{e:?}");
    let f = joint_errors(&flat(&t), &t);
    // The arms are 20-45 cm forward of the root: the flat skeleton is far off.
    assert!(f.mpjpe_mm > 100.0, "{f:?}");
    assert!(f.pa_mpjpe_mm > 30.0 && f.pa_mpjpe_mm <= f.mpjpe_mm, "{f:?}");
}

#[test]
fn the_view_frame_puts_the_root_on_the_axis_and_keeps_lengths() {
    let s = skeleton();
    let t = truth_in_view(&s);
    let r = mid(t[6], t[7]);
    assert!(r.iter().all(|v| v.abs() < 1e-9), "{r:?}");
    let len = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    assert!((len(s[0], s[11]) - len(t[0], t[11])).abs() < 1e-9);
    // The arms still point towards the camera (negative z).
    assert!(t[4][2] < -0.3 && t[5][2] < -0.3, "{t:?}");
}

#[test]
fn a_body_with_its_depth_reversed_scores_worse_than_flat() {
    let t = truth_in_view(&skeleton());
    let reversed = t.map(|p| [p[0], p[1], -p[2]]);
    let e = joint_errors(&reversed, &t);
    let f = joint_errors(&flat(&t), &t);
    assert!(e.mpjpe_mm > f.mpjpe_mm, "{e:?} vs flat {f:?}");
}

#[test]
fn the_floor_is_the_true_pose_on_the_fits_skeleton() {
    let t = truth_in_view(&skeleton());
    // A fit in the true pose with the truth's skeleton is at the floor's zero.
    let same = joint_errors(&proportion_floor(&t, &t), &t);
    assert!(same.mpjpe_mm < 1e-3, "{same:?}");
    // A fit with longer bones, in another pose: the floor keeps the truth's bone
    // directions and takes the fit's lengths.
    let mut fit = t.map(|p| [1.2 * p[0], 1.2 * p[2], 1.2 * p[1]]);
    fit[4][0] += 0.1;
    let floor = proportion_floor(&t, &fit);
    let len = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    for (a, b) in BONES {
        assert!((len(floor[a], floor[b]) - len(fit[a], fit[b])).abs() < 1e-9);
        let (u, w) = (
            (Vector3::from(floor[b]) - Vector3::from(floor[a])).normalize(),
            (Vector3::from(t[b]) - Vector3::from(t[a])).normalize(),
        );
        assert!(u.dot(&w) > 1.0 - 1e-9, "bone {a}-{b}");
    }
    let e = joint_errors(&floor, &t);
    assert!(e.mpjpe_mm > 10.0 && e.pa_mpjpe_mm < e.mpjpe_mm, "{e:?}");
}

#[test]
fn unmirror_swaps_sides_and_negates_x() {
    let t = truth_in_view(&skeleton());
    let mirrored = t.map(|p| [-p[0], p[1], p[2]]);
    // The mirror image of a left wrist is a right wrist: swapping the labels
    // of the mirrored points and negating x gives the original back.
    let mut relabelled = mirrored;
    for k in (0..12).step_by(2) {
        relabelled.swap(k, k + 1);
    }
    let back = unmirror(&relabelled);
    for (a, b) in back.iter().zip(&t) {
        assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-12), "{a:?} {b:?}");
    }
}

fn write_set(dir: &Path, manifest: &str) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join(REAL_MANIFEST), manifest).unwrap();
}

fn manifest_with(file: &str, joints: &str, bbox: &str) -> String {
    format!(
        r#"{{"format": "{REAL_FORMAT}", "photos": [{{"file": "{file}", "dataset": "t",
        "joints_3d": {{{joints}}}, "person_box": {bbox}}}]}}"#
    )
}

fn all_joints(z: f64) -> String {
    LIMB_JOINTS
        .iter()
        .map(|n| format!(r#""{n}": [0.1, 0.2, {z}]"#))
        .collect::<Vec<_>>()
        .join(", ")
}

#[test]
fn a_good_manifest_loads() {
    let dir = std::env::temp_dir().join(format!("real3d-ok-{}", std::process::id()));
    write_set(
        &dir,
        &manifest_with("a/b.jpg", &all_joints(3.0), "[1, 2, 30, 40]"),
    );
    let set = RealSet::load(&dir).unwrap();
    assert_eq!(set.photos.len(), 1);
    assert_eq!(set.photos[0].path, dir.join("a/b.jpg"));
    assert_eq!(set.photos[0].joints[11], [0.1, 0.2, 3.0]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_manifests_are_refused_naming_the_file_and_the_problem() {
    let dir = std::env::temp_dir().join(format!("real3d-bad-{}", std::process::id()));
    let cases = [
        (
            manifest_with("../x.jpg", &all_joints(3.0), "[1, 2, 30, 40]"),
            "inside the folder",
        ),
        (
            manifest_with("/x.jpg", &all_joints(3.0), "[1, 2, 30, 40]"),
            "inside the folder",
        ),
        (
            manifest_with("x.jpg", &all_joints(-1.0), "[1, 2, 30, 40]"),
            "in front of the camera",
        ),
        (
            manifest_with("x.jpg", r#""left_hip": [0, 0, 3]"#, "[1, 2, 30, 40]"),
            "has no left_shoulder",
        ),
        (
            manifest_with("x.jpg", &all_joints(3.0), "[1, 2, 0, 40]"),
            "is not a box",
        ),
        (
            r#"{"format": "other", "photos": []}"#.to_string(),
            "expected",
        ),
        ("not json".to_string(), "real3d.json"),
    ];
    for (text, problem) in cases {
        write_set(&dir, &text);
        let e = RealSet::load(&dir).unwrap_err().to_string();
        assert!(e.contains(REAL_MANIFEST) && e.contains(problem), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
    let e = RealSet::load(&dir).unwrap_err().to_string();
    assert!(e.contains("cannot read"), "{e}");
}

#[test]
fn the_limb_joints_are_named_alike_in_the_landmarks_and_the_smpl_joints() {
    assert_eq!(LIMB_JOINTS[0], "left_shoulder");
    assert_eq!(LIMB_JOINTS[11], "right_ankle");
    for name in LIMB_JOINTS {
        assert!(SMPL24_NAMES.contains(&name), "{name} is no SMPL-24 joint");
    }
    assert!(limb_joints_of(&vec![[0.0; 3]; 24]).is_some());
}
