use densebody_synth::*;
use std::sync::Arc;

#[test]
#[ignore]
fn look() {
    let model = Arc::new(testmodel::tube_man());
    let poses = PoseSources::procedural_only(&model).unwrap();
    let s = Synthesizer::new(model, SynthConfig::default(), poses).unwrap();
    let mut v = Vec::new();
    let t = std::time::Instant::now();
    for i in 0..12 {
        let x = s.generate(1, Split::Train, i).unwrap();
        let f = sample_crop_frame(&x.meta.camera, x.meta.root_depth).unwrap();
        v.push((x, f));
    }
    eprintln!("{:?}", t.elapsed() / 12);
    preview::write_contact_sheet(&v, 4, std::path::Path::new("/tmp/synth_look.png")).unwrap();
}
