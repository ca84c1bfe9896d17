#![no_main]
//! Any bytes: the HDF5 reader returns values or an error, never panics or hangs.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(f) = beckon_formats::Hdf5File::open(data) {
        if let Ok(children) = f.children("/") {
            for c in children.iter().take(8) {
                let _ = f.dataset_f32(c);
                let _ = f.attribute(c, "weight_names");
                let _ = f.children(c);
            }
        }
        let _ = f.attribute("/", "model_config");
    }
});
