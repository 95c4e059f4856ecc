//! SMPL-family .npz reading (zip + .npy headers + arrays) of any bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(arrays) = densebody_body::smpl::read_npz(data, "fuzz.npz") {
        // Building a model from what was read must fail cleanly too.
        let _ = densebody_body::smpl::from_arrays(&arrays, "fuzz", "fuzz.npz", &Default::default());
    }
});
