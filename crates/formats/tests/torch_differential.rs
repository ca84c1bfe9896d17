//! Our PyTorch checkpoint reader against burn's `pytorch-reader` on Ultralytics' `yolo11n-pose.pt`
//! (../shared/models/source; required in CI): the same tensors under the same `state_dict` names,
//! with the same shapes and values. Ours keeps the pickled tree; it is flattened here the way
//! `state_dict()` (and `pytorch-reader`) name a module's parameters and buffers.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::collections::BTreeMap;
use std::path::Path;

use beckon_formats::{read_torch, TorchTensor, Value};

fn key(v: &Value) -> Option<String> {
    match v {
        Value::Str(s) => Some(s.clone()),
        Value::Int(i) => Some(i.to_string()),
        _ => None,
    }
}

/// A module's `__dict__`: its three tables merged (`None` entries and non-persistent buffers
/// left out), as `state_dict()` does; `None` for any other object.
fn module_entries(state: &Value) -> Option<Vec<(String, &Value)>> {
    let Value::Dict(attrs) = state else { return None };
    let get = |name: &str| attrs.iter().find(|(k, _)| key(k).as_deref() == Some(name)).map(|(_, v)| v);
    let tables: Vec<&Value> = ["_parameters", "_buffers", "_modules"].iter().map(|t| get(t)).collect::<Option<_>>()?;
    let non_persistent: Vec<String> = match get("_non_persistent_buffers_set") {
        Some(Value::Set(names) | Value::List(names)) => names.iter().filter_map(key).collect(),
        _ => Vec::new(),
    };
    let mut out = Vec::new();
    for (i, table) in tables.into_iter().enumerate() {
        let Value::Dict(entries) = table else { return None };
        for (k, v) in entries {
            let name = key(k)?;
            if matches!(v, Value::None) || (i == 1 && non_persistent.contains(&name)) {
                continue;
            }
            out.push((name, v));
        }
    }
    Some(out)
}

fn walk<'v>(v: &'v Value, path: &mut Vec<String>, out: &mut BTreeMap<String, &'v TorchTensor>) {
    let mut descend = |name: String, child: &'v Value, out: &mut BTreeMap<String, &'v TorchTensor>| {
        path.push(name);
        walk(child, path, out);
        path.pop();
    };
    match v {
        Value::Dict(entries) => entries.iter().filter_map(|(k, c)| key(k).map(|k| (k, c))).for_each(|(k, c)| descend(k, c, out)),
        Value::List(items) | Value::Tuple(items) => items.iter().enumerate().for_each(|(i, c)| descend(i.to_string(), c, out)),
        Value::Object { state, .. } => {
            if let Some(entries) = module_entries(state) {
                entries.into_iter().for_each(|(k, c)| descend(k, c, out));
            }
        }
        Value::Tensor(t) => {
            out.insert(path.join("."), t);
        }
        _ => {}
    }
}

#[test]
fn yolo_pose_reads_the_same_as_with_pytorch_reader() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/models/source/yolo11n-pose.pt");
    let Ok(bytes) = std::fs::read(&path) else {
        assert!(std::env::var_os("CI").is_none(), "CI needs {}", path.display());
        return;
    };
    let ours = read_torch(&bytes).unwrap();
    let mut tensors = BTreeMap::new();
    walk(&ours.root, &mut Vec::new(), &mut tensors);

    let theirs = pytorch_reader::PytorchReader::new(&path).unwrap();
    let mut their_names: Vec<String> = theirs.keys();
    their_names.sort();
    let our_names: Vec<String> = tensors.keys().cloned().collect();
    assert_eq!(our_names, their_names, "the same tensor names");
    assert!(our_names.len() > 100, "{} tensors", our_names.len());
    let mut compared = 0;
    for name in &our_names {
        let (mine, other) = (tensors[name], theirs.get(name).unwrap());
        assert_eq!(mine.shape.as_slice(), other.shape(), "shape of {name}");
        let raw = other.read().unwrap();
        let values: Vec<f32> = match other.dtype() {
            pytorch_reader::DType::F32 => raw.chunks(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            pytorch_reader::DType::F16 => raw.chunks(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            // Integer buffers (batch counts): compared through our widening, as f32.
            pytorch_reader::DType::I64 => raw.chunks(8).map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
            d => panic!("{name}: dtype {d:?} not expected in this checkpoint"),
        };
        let Ok(ours) = ours.tensor_f32(mine) else {
            assert_eq!(other.dtype(), pytorch_reader::DType::I64, "{name}: only integer tensors are not floats");
            continue;
        };
        assert!(ours.iter().map(|v| v.to_bits()).eq(values.iter().map(|v| v.to_bits())), "values of {name}");
        compared += 1;
    }
    eprintln!("{} tensors, {compared} compared value by value", our_names.len());
    assert!(compared > 100);
}
