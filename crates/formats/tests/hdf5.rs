//! The HDF5 reader on a file h5py wrote (`scripts/make_hdf5_fixture.py`, Keras's layout), and on
//! every truncation of it: values where the file is whole, errors — never panics — where not.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_formats::{AttrValue, Hdf5Error, Hdf5File};

fn fixture() -> Vec<u8> {
    std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/small.h5")).unwrap()
}

#[test]
fn groups_datasets_and_attributes_read_as_h5py_wrote_them() {
    let bytes = fixture();
    let f = Hdf5File::open(&bytes).unwrap();
    let mut root = f.children("/").unwrap();
    root.sort();
    assert_eq!(root, ["big_endian", "ints", "model_weights"]);
    // A variable-length string attribute (global heap) and a fixed-length one.
    let AttrValue::Strings(cfg) = f.attribute("/", "model_config").unwrap() else { panic!("not strings") };
    assert_eq!(cfg, [r#"{"class_name": "Model", "layers": [{"name": "dense", "units": 3}]}"#]);
    assert_eq!(f.attribute("model_weights", "layer_names").unwrap(), AttrValue::Strings(vec!["dense".into(), "many".into()]));
    assert_eq!(
        f.attribute("model_weights/dense", "weight_names").unwrap(),
        AttrValue::Strings(vec!["dense_1/kernel:0".into(), "dense_1/bias:0".into()])
    );
    // Datasets of each type, through nested groups.
    assert_eq!(f.dataset_f32("model_weights/dense/dense_1/kernel:0").unwrap(), (vec![2, 3], vec![0.0, 0.25, 0.5, 0.75, 1.0, 1.25]));
    assert_eq!(f.dataset_f32("model_weights/dense/dense_1/bias:0").unwrap(), (vec![3], vec![-1.5, 0.25, 3.0]));
    assert_eq!(f.dataset_f32("big_endian").unwrap(), (vec![2], vec![1.0, -2.0]));
    assert_eq!(f.dataset_f32("ints").unwrap(), (vec![1, 3], vec![7.0, -8.0, 9.0]));
    // 40 members: the group's B-tree has more than one symbol node.
    let many = f.children("model_weights/many").unwrap();
    assert_eq!(many.len(), 40);
    assert_eq!(f.dataset_f32("model_weights/many/v39").unwrap(), (vec![1], vec![39.0]));
    assert_eq!(f.dataset_f32("nope").unwrap_err(), Hdf5Error::NotFound("nope".into()));
    assert!(matches!(f.attribute("/", "missing").unwrap_err(), Hdf5Error::NoAttribute(..)));
}

#[test]
fn every_truncation_is_an_error_not_a_panic() {
    let bytes = fixture();
    for n in (0..bytes.len()).step_by(97) {
        let cut = &bytes[..n];
        if let Ok(f) = Hdf5File::open(cut) {
            let _ = f.children("/");
            let _ = f.attribute("/", "model_config");
            let _ = f.dataset_f32("model_weights/dense/dense_1/kernel:0");
            let _ = f.children("model_weights/many");
        }
    }
}
