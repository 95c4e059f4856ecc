//! Map re-sampling and crop-frame conversion with arbitrary (NaN, inf, huge)
//! values: vertices out, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn mapper() -> &'static (densebody_body::BodyModel, densebody_uvmap::UvMapper) {
    static M: OnceLock<(densebody_body::BodyModel, densebody_uvmap::UvMapper)> = OnceLock::new();
    M.get_or_init(|| {
        let model = densebody_uvmap::synthetic::cube(3);
        let layout = model.uv.clone().expect("synthetic cube has UVs");
        let m = densebody_uvmap::UvMapper::new(&model, &layout, 32).expect("tables");
        (model, m)
    })
}

fuzz_target!(|data: &[u8]| {
    let (model, m) = mapper();
    let floats: Vec<f32> = data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    if floats.is_empty() {
        return;
    }
    let map: Vec<f32> = (0..m.map_len()).map(|i| floats[i % floats.len()]).collect();
    let verts = m.resample(&map).expect("a map of the right size re-samples");
    assert_eq!(verts.len(), model.num_vertices());
    let _ = m.resample(&floats); // wrong size: an error, not a panic
    let _ = m.render(&verts);
    let f = |i: usize| floats[i % floats.len()];
    let intr = densebody_uvmap::Intrinsics { fx: f(0), fy: f(1), cx: f(2), cy: f(3) };
    let crop = densebody_uvmap::CropBox { x: f(4), y: f(5), width: f(6), height: f(7) };
    if let Ok(frame) = densebody_uvmap::CropFrame::new(intr, crop, f(8)) {
        let pts = frame.points_from_map(&verts);
        let _ = frame.points_to_map(&pts);
    }
});
