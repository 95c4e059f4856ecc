//! The one-frame BVH export carries the fitted pose: read back and retargeted onto
//! the same rig it reproduces the posed skeleton.

mod common;

use common::*;
use densebody_body::bvh::{self, smpl_index};
use densebody_body::Pose;
use densebody_export::{export, Avatar, ExportOptions, RigPreset};
use nalgebra::Vector3;

#[test]
fn bvh_round_trip_reproduces_the_pose() {
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let beta = [0.5, 0.5, -0.5];
    for preset in [
        RigPreset::Mixamo,
        RigPreset::GameEngine,
        RigPreset::Cmu,
        RigPreset::Full,
    ] {
        let rig = preset.resolve(&m).unwrap();
        let names = &m.rigs[rig].joint_names;
        let smpl = smpl_index(names);
        let full = test_pose(&m, rig);
        // Only joints a BVH retarget drives (the SMPL-named ones) are rotated.
        let pose = Pose {
            rotations: full
                .rotations
                .iter()
                .zip(&smpl)
                .map(|(r, s)| if s.is_some() { *r } else { [0.0; 3] })
                .collect(),
            translation: full.translation,
        };
        let av = Avatar::new(&m, rig, &beta, pose.clone()).unwrap();
        let f = dir.path().join(format!("{preset:?}.bvh"));
        export(&av, &ExportOptions::default(), &f).unwrap();
        let b = bvh::load(&f).unwrap();
        assert_eq!(b.joints.len(), names.len());
        assert_eq!(b.num_frames(), 1);
        let motion = bvh::retarget(&b, &m, rig, &beta, &f.display().to_string()).unwrap();
        let want = m.pose(rig, &beta, &pose).unwrap().joints;
        let got = m.pose(rig, &beta, &motion.poses[0]).unwrap().joints;
        let (w0, g0) = (Vector3::from(want[0]), Vector3::from(got[0]));
        let worst = want
            .iter()
            .zip(&got)
            .map(|(w, g)| ((Vector3::from(*w) - w0) - (Vector3::from(*g) - g0)).norm())
            .fold(0.0f32, f32::max);
        for (j, (w, g)) in want.iter().zip(&got).enumerate() {
            let d = ((Vector3::from(*w) - w0) - (Vector3::from(*g) - g0)).norm();
            if d > 1e-3 {
                eprintln!("{preset:?} {}: {d}", names[j]);
            }
        }
        assert!(worst < 1e-3, "{preset:?}: joints differ by {worst} m");
    }
}
