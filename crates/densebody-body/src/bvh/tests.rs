use super::*;
use crate::SMPL24_NAMES;
use nalgebra::Matrix3;
use nalgebra::{Rotation3, Vector3};

const SMALL: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 2 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 0 0 0 0 0 0
0 0 0 90 0 0 0 0 30
";

#[test]
fn parses_hierarchy_channels_and_motion() {
    let b = parse(SMALL, "small.bvh").unwrap();
    assert_eq!(b.joints.len(), 2);
    assert_eq!(b.num_channels, 9);
    assert_eq!(b.num_frames(), 2);
    assert!((b.fps() - 2.0).abs() < 1e-12);
    assert_eq!(b.joints[1].parent, Some(0));
    assert_eq!(b.joints[1].first_channel, 6);
    assert_eq!(b.joints[1].end_site, Some([0.0, 1.0, 0.0]));
    let w0 = b.world(Some(0));
    assert!((w0[1].1 - Vector3::new(1.0, 4.0, 3.0)).norm() < 1e-12);
    // Frame 1: root Z 90 deg turns the chest offset (0,2,0) to (-2,0,0).
    let w1 = b.world(Some(1));
    assert!(
        (w1[1].1 - Vector3::new(-2.0, 0.0, 0.0)).norm() < 1e-9,
        "{:?}",
        w1[1].1
    );
    // Channel order Y X Z: chest local = Rz(30) (the only non-zero).
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), 120f64.to_radians());
    assert!((w1[1].0 - rz.matrix()).norm() < 1e-9);
}

#[test]
fn channel_order_is_respected() {
    let text = SMALL.replace("0 0 0 90 0 0 0 0 30", "0 0 0 90 90 0 0 0 0");
    let b = parse(&text, "t.bvh").unwrap();
    // Root order Z X Y: R = Rz(90) * Rx(90).
    let want = Rotation3::from_axis_angle(&Vector3::z_axis(), 90f64.to_radians())
        * Rotation3::from_axis_angle(&Vector3::x_axis(), 90f64.to_radians());
    assert!((b.local(Some(1), 0).0 - want.matrix()).norm() < 1e-9);
    let wrong = Rotation3::from_axis_angle(&Vector3::x_axis(), 90f64.to_radians())
        * Rotation3::from_axis_angle(&Vector3::z_axis(), 90f64.to_radians());
    assert!((b.local(Some(1), 0).0 - wrong.matrix()).norm() > 0.5);
}

#[test]
fn malformed_files_name_file_and_line() {
    let cases = [
        (SMALL.replace("MOTION", "MOTOIN"), "line 16", "MOTION"),
        (
            SMALL.replace("Xrotation Zrotation", "Wrotation Zrotation"),
            "line 9",
            "unknown channel",
        ),
        (
            SMALL.replace("0 0 0 90 0 0 0 0 30\n", "0 0 0 90\n"),
            "line",
            "ends in frame 2",
        ),
        (
            SMALL.replace("OFFSET 0 2 0", "OFFSET 0 x 0"),
            "line 8",
            "expected a number",
        ),
        (
            SMALL.replace("Frame Time: 0.5", "Frame Time: 0"),
            "line 18",
            "frame time",
        ),
        (
            SMALL.replace("JOINT Chest", "JOINT Hips"),
            "line 6",
            "appears twice",
        ),
        (SMALL.replace("HIERARCHY", ""), "line 2", "HIERARCHY"),
        (format!("{SMALL}1 2 3\n"), "line", "after the last"),
    ];
    for (text, line, what) in cases {
        let e = parse(&text, "bad.bvh").unwrap_err().to_string();
        assert!(e.starts_with("bad.bvh: "), "{e}");
        assert!(e.contains(line) && e.contains(what), "{e}");
    }
}

#[test]
fn text_round_trip() {
    let b = parse(SMALL, "small.bvh").unwrap();
    let again = parse(&b.to_text(), "again.bvh").unwrap();
    assert_eq!(again.joints, b.joints);
    for (x, y) in again.motion.iter().zip(&b.motion) {
        assert!((x - y).abs() < 1e-5);
    }
}

#[test]
fn name_conventions() {
    let cmu = [
        "Hips",
        "LHipJoint",
        "LeftUpLeg",
        "LowerBack",
        "Spine",
        "Spine1",
    ];
    assert_eq!(NameConvention::detect(&cmu), NameConvention::Cmu);
    assert_eq!(NameConvention::Cmu.smpl_index("Spine1"), Some(9));
    let mix = [
        "mixamorig:Hips",
        "mixamorig:Spine",
        "mixamorig:Spine1",
        "mixamorig:Spine2",
        "mixamorig:LeftUpLeg",
    ];
    assert_eq!(NameConvention::detect(&mix), NameConvention::Mixamo);
    assert_eq!(
        smpl_index(&mix),
        vec![Some(0), Some(3), Some(6), Some(9), Some(1)]
    );
    assert_eq!(smpl_index(&["Hips", "Spine2"]), vec![Some(0), Some(9)]);
    assert_eq!(
        NameConvention::detect(&["pelvis", "left_hip", "L_Knee"]),
        NameConvention::Smpl
    );
    assert_eq!(
        smpl_index(&["Pelvis", "L_Knee", "nothing"]),
        vec![Some(0), Some(4), None]
    );
    assert_eq!(
        NameConvention::detect(&["pelvis", "thigh_l", "calf_l", "spine_01"]),
        NameConvention::GameEngine
    );
    // Every table covers all 24 SMPL joints exactly once.
    for c in NameConvention::ALL {
        let mut idx: Vec<usize> = c.table().iter().map(|t| t.1).collect();
        idx.sort();
        idx.dedup();
        assert_eq!(idx, (0..24).collect::<Vec<_>>(), "{c:?}");
    }
}

/// A SMPL-named stick figure: T-pose when `arm_drop` is 0, arms lowered by `arm_drop` rad.
fn stick(arm_drop: f64) -> TargetSkeleton {
    let parents = crate::SMPL24_PARENTS;
    let mut heads = vec![Vector3::zeros(); 24];
    let (c, s) = (arm_drop.cos(), arm_drop.sin());
    let pos = |i: usize| -> Vector3<f64> {
        let side = |l: bool| if l { 1.0 } else { -1.0 };
        match i {
            0 => Vector3::new(0.0, 1.0, 0.0),
            1 | 2 => Vector3::new(0.1 * side(i == 1), 0.95, 0.0),
            3 => Vector3::new(0.0, 1.1, 0.0),
            4 | 5 => Vector3::new(0.1 * side(i == 4), 0.5, 0.0),
            6 => Vector3::new(0.0, 1.2, 0.0),
            7 | 8 => Vector3::new(0.1 * side(i == 7), 0.08, 0.0),
            9 => Vector3::new(0.0, 1.35, 0.0),
            10 | 11 => Vector3::new(0.1 * side(i == 10), 0.02, 0.12),
            12 => Vector3::new(0.0, 1.5, 0.0),
            13 | 14 => Vector3::new(0.05 * side(i == 13), 1.45, 0.0),
            15 => Vector3::new(0.0, 1.6, 0.0),
            _ => {
                let l = i.is_multiple_of(2);
                let k = ((i - 16) / 2) as f64; // shoulder 0, elbow 1, wrist 2, hand 3
                let r = [0.0, 0.3, 0.55, 0.63][k as usize];
                Vector3::new(side(l) * (0.18 + r * c), 1.45 - r * s, 0.0)
            }
        }
    };
    for (i, h) in heads.iter_mut().enumerate() {
        *h = pos(i);
    }
    let tails = (0..24)
        .map(|i| match parents.iter().position(|p| *p == Some(i)) {
            Some(ch) => heads[ch],
            None => heads[i] + (heads[i] - heads[parents[i].unwrap_or(0)]).normalize() * 0.05,
        })
        .collect();
    TargetSkeleton {
        names: SMPL24_NAMES.iter().map(|s| s.to_string()).collect(),
        parents: parents.to_vec(),
        heads,
        tails,
    }
}

/// A BVH whose rest is `sk` (T-pose), animated with `frames` of per-joint local Z-rotations.
fn bvh_of(sk: &TargetSkeleton, frames: &[Vec<f64>]) -> Bvh {
    let mut joints = Vec::new();
    for j in 0..sk.names.len() {
        let off = match sk.parents[j] {
            Some(p) => sk.heads[j] - sk.heads[p],
            None => sk.heads[j],
        };
        let leaf = !sk.parents.contains(&Some(j));
        let channels = if j == 0 {
            vec![
                Channel::Xposition,
                Channel::Yposition,
                Channel::Zposition,
                Channel::Zrotation,
            ]
        } else {
            vec![Channel::Zrotation]
        };
        joints.push(BvhJoint {
            name: sk.names[j].clone(),
            parent: sk.parents[j],
            offset: [off.x, off.y, off.z],
            first_channel: if j == 0 { 0 } else { 3 + j },
            end_site: leaf.then(|| {
                let e = sk.tails[j] - sk.heads[j];
                [e.x, e.y, e.z]
            }),
            channels,
        });
    }
    let n = sk.names.len() + 3;
    let mut motion = Vec::new();
    for f in frames {
        let mut row = vec![0.0; n];
        row[3..].copy_from_slice(f);
        motion.extend(row);
    }
    Bvh {
        joints,
        frame_time: 1.0 / 30.0,
        num_channels: n,
        motion,
    }
}

#[test]
fn retarget_compensates_rest_pose() {
    let t = stick(0.0);
    let a = stick(0.8);
    let mut raise = vec![0.0; 24];
    raise[16] = 30.0; // left shoulder up 30 deg about +Z
    let bvh = bvh_of(&t, &[vec![0.0; 24], raise]);
    let rt = retarget_to_skeleton(&bvh, &a, "t.bvh").unwrap();
    assert!((rt.scale - 1.0).abs() < 1e-9);
    let w0 = bvh.world(Some(0));
    let w1 = bvh.world(Some(1));
    for (f, w) in [(0, &w0), (1, &w1)] {
        // Target upper-arm direction after retargeting equals the BVH's.
        let d = &rt.world_deltas[f];
        let dir_t = d[16] * (a.heads[18] - a.heads[16]).normalize();
        let dir_b = (w[18].1 - w[16].1).normalize();
        assert!(
            (dir_t - dir_b).norm() < 1e-9,
            "frame {f}: {dir_t:?} vs {dir_b:?}"
        );
        // Legs are unchanged (same rest).
        assert!((d[4] - Matrix3::identity()).norm() < 1e-9);
    }
    // Without compensation the A-pose arm would stay 0.8 rad below the BVH's.
    let plain = rt.world_deltas[0][16] * (a.heads[18] - a.heads[16]).normalize();
    assert!(plain.y.abs() < 1e-9);
}

#[test]
fn retarget_root_motion_scales() {
    let t = stick(0.0);
    let mut small = t.clone();
    for h in small.heads.iter_mut().chain(small.tails.iter_mut()) {
        *h *= 0.5;
    }
    let mut f1 = vec![0.0; 24];
    f1[0] = 90.0;
    let mut bvh = bvh_of(&t, &[vec![0.0; 24], f1]);
    // Frame 1 moves the hips 1 unit along +X.
    bvh.motion[bvh.num_channels] = 1.0;
    let rt = retarget_to_skeleton(&bvh, &small, "t.bvh").unwrap();
    assert!((rt.scale - 0.5).abs() < 1e-9);
    let moved = rt.root_positions[1] - rt.root_positions[0];
    assert!(
        (moved - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-9,
        "{moved:?}"
    );
}

#[test]
fn retarget_rejects_unknown_names() {
    let mut t = stick(0.0);
    for n in t.names.iter_mut() {
        *n = format!("bone_{n}");
    }
    let bvh = bvh_of(&stick(0.0), &[vec![0.0; 24]]);
    let e = retarget_to_skeleton(&bvh, &t, "x.bvh")
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.bvh") && e.contains("missing: pelvis"), "{e}");
}

#[test]
fn cmu_clip_parses_if_installed() {
    let p = std::path::Path::new("/usr/share/assimp/models/BVH/01_01.bvh");
    if !p.exists() {
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("{} missing: apt-get install assimp-testmodels", p.display());
        }
        eprintln!(
            "skipping: {} not installed (apt-get install assimp-testmodels)",
            p.display()
        );
        return;
    }
    let b = load(p).unwrap();
    assert_eq!(b.joints.len(), 31);
    assert_eq!(b.num_frames(), 2752);
    assert!((b.fps() - 120.0).abs() < 0.01);
    assert_eq!(
        NameConvention::detect(&b.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>()),
        NameConvention::Cmu
    );
    // Retarget the clip onto the SMPL stick figure: every frame finite, limbs follow.
    let rt = retarget_to_skeleton(&b, &stick(0.8), "01_01.bvh").unwrap();
    assert_eq!(rt.world_deltas.len(), 2752);
    assert!(rt
        .root_positions
        .iter()
        .all(|p| p.iter().all(|x| x.is_finite())));
}
