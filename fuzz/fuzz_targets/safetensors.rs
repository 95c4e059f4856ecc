//! Body-model assets: safetensors header + JSON metadata + tensor validation.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = densebody_body::asset::load_bytes(data, "fuzz.safetensors");
    // The header alone, as a prefix of the real asset would carry it: 8-byte length
    // + JSON. Fuzzing the JSON with a valid length reaches the metadata checks.
    let mut framed = (data.len() as u64).to_le_bytes().to_vec();
    framed.extend_from_slice(data);
    let _ = densebody_body::asset::load_bytes(&framed, "fuzz.safetensors");
});
