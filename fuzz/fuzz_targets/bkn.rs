//! Any bytes as a Beckon checkpoint (`.bkn`): loading must give a model or an error — never a
//! panic, an abort or an allocation the weights do not back. Seeds: `models/default.bkn` and
//! `crates/models/tests/fixtures/*.bkn`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = beckon_models::checkpoint::load_bytes(std::path::Path::new("fuzz.bkn"), data);
});
