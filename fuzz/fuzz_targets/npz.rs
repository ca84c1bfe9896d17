//! Any bytes as an `.npz`: the reader must return an array or an error, never panic, hang or
//! allocate without bound. Seeds: `crates/dataset/tests/fixtures/*.npz`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(arrays) = beckon_formats::read_npz(data) {
        for (_, a) in arrays {
            let _ = a.to_f64_vec();
        }
    }
    let _ = beckon_formats::read_npy(data);
});
