//! The restricted pickle decoder and the SMPL .pkl reader: any bytes, never code.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = densebody_body::pickle::parse(data, "fuzz.pkl");
    if let Ok(arrays) = densebody_body::smpl::read_pkl(data, "fuzz.pkl") {
        let _ = densebody_body::smpl::from_arrays(&arrays, "fuzz", "fuzz.pkl", &Default::default());
    }
});
