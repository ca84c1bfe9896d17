//! Our HDF5 reader against `hdf5-reader` (an independent pure-Rust decoder) on the Keras weight
//! file of `fer` (../shared/models/source/emotion_model.hdf5; required in CI) and on the h5py
//! fixture: the same groups, the same datasets, the same shapes and values.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::path::Path;

use beckon_formats::Hdf5File;

/// Every dataset path under `group` in their tree, with its shape and f32 values.
fn theirs(group: &hdf5_reader::group::Group, prefix: &str, out: &mut Vec<(String, Vec<usize>, Vec<f32>)>, groups_out: &mut Vec<String>) {
    let (groups, datasets) = group.members().unwrap();
    for d in datasets {
        let path = format!("{prefix}{}", d.name());
        let shape = d.shape().iter().map(|&n| n as usize).collect();
        // Read as stored and widened as ours does (f32, f64 and integers to f32).
        let values: Vec<f32> = if let Ok(a) = d.read_array::<f32>() {
            a.iter().copied().collect()
        } else if let Ok(a) = d.read_array::<f64>() {
            a.iter().map(|&v| v as f32).collect()
        } else if let Ok(a) = d.read_array::<i32>() {
            a.iter().map(|&v| v as f32).collect()
        } else if let Ok(a) = d.read_array::<i16>() {
            a.iter().map(|&v| f32::from(v)).collect()
        } else {
            d.read_array::<i64>().unwrap_or_else(|e| panic!("{path}: {e}")).iter().map(|&v| v as f32).collect()
        };
        out.push((path, shape, values));
    }
    for g in groups {
        groups_out.push(format!("{prefix}{}", g.name()));
        theirs(&g, &format!("{prefix}{}/", g.name()), out, groups_out);
    }
}

fn compare(what: &str, bytes: &[u8]) -> usize {
    let f = Hdf5File::open(bytes).unwrap();
    let file = hdf5_reader::Hdf5File::from_bytes(bytes).unwrap();
    let (mut expected, mut their_groups) = (Vec::new(), Vec::new());
    theirs(&file.root_group().unwrap(), "", &mut expected, &mut their_groups);
    assert!(!expected.is_empty(), "{what}: no datasets");
    for (path, shape, values) in &expected {
        let (our_shape, ours) = f.dataset_f32(path).unwrap_or_else(|e| panic!("{what}: {path}: {e}"));
        assert_eq!(&our_shape, shape, "{what}: shape of {path}");
        assert!(ours.iter().map(|v| v.to_bits()).eq(values.iter().map(|v| v.to_bits())), "{what}: values of {path}");
    }
    // And the same tree: every member we list is one of their datasets or groups.
    let mut groups = vec![String::new()];
    while let Some(g) = groups.pop() {
        let root = if g.is_empty() { "/" } else { g.as_str() };
        for name in f.children(root).unwrap() {
            let path = if g.is_empty() { name } else { format!("{g}/{name}") };
            if !expected.iter().any(|(p, _, _)| p == &path) {
                assert!(their_groups.contains(&path), "{what}: {path} is ours only");
                groups.push(path);
            }
        }
    }
    expected.len()
}

#[test]
fn the_fixture_and_the_emotion_weights_read_the_same_as_with_hdf5_reader() {
    let fixture = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/small.h5")).unwrap();
    assert!(compare("small.h5", &fixture) >= 44);
    let fer = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/models/source/emotion_model.hdf5");
    match std::fs::read(&fer) {
        Ok(bytes) => assert!(compare("emotion_model.hdf5", &bytes) > 10),
        Err(_) => assert!(std::env::var_os("CI").is_none(), "CI needs {}", fer.display()),
    }
}
