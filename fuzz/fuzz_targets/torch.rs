#![no_main]
//! Any bytes as a torch checkpoint's pickle (and as a whole checkpoint): never a panic.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = beckon_formats::unpickle_torch(data);
    if let Ok(ck) = beckon_formats::read_torch(data) {
        if let beckon_formats::Value::Tensor(t) = &ck.root {
            let _ = ck.tensor_f32(t);
        }
    }
});
