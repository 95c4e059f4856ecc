//! BVH parsing of any text, then forward kinematics of every frame parsed.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(b) = densebody_body::bvh::parse(text, "fuzz.bvh") {
        for f in 0..b.num_frames().min(4) {
            let _ = b.world(Some(f));
        }
        let _ = b.world(None);
        let _ = b.to_text();
    }
});
