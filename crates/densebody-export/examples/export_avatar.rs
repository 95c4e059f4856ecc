//! Writes an avatar of the embedded model: `export_avatar OUT.{glb,gltf,usda,obj,bvh} [rig] [rest]`.
use densebody_export::{export, Avatar, ExportOptions, RigPreset};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .ok_or("usage: export_avatar OUT [mixamo|game-engine|cmu|full] [a|t|fitted]")?;
    let preset: RigPreset = args.get(2).map_or(Ok(RigPreset::Full), |s| s.parse())?;
    let rest = args.get(3).map_or(Ok(Default::default()), |s| s.parse())?;
    let m = densebody_body::default_model()?;
    let rig = preset.resolve(&m)?;
    let mut pose = densebody_body::Pose::rest(m.rigs[rig].joint_names.len());
    pose.rotations[0] = [0.0, 0.4, 0.0];
    let av = Avatar::new(&m, rig, &[0.5, -0.3], pose)?;
    export(
        &av,
        &ExportOptions {
            rest,
            shape_keys: true,
            ..Default::default()
        },
        std::path::Path::new(out),
    )?;
    Ok(())
}
