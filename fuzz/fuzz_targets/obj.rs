//! OBJ parsing: the SMPL UV .obj reader (indices checked against a model, and
//! checked before tobj sees them).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // A small model: 4 vertices, 2 faces.
    let faces = [[0u32, 1, 2], [0, 2, 3]];
    let _ = densebody_body::smpl_uv::uv_from_obj_bytes(data, "fuzz.obj", &faces, 4);
});
