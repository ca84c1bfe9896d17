//! Any bytes as a pickle. Seeds: `crates/dataset/tests/fixtures/*.pkl`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = beckon_formats::unpickle(data);
});
