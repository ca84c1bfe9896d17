//! Our ONNX writer against an independent protobuf decoder: tract's `ModelProto` (prost, from
//! `onnx.proto`) decodes a graph with every attribute and initialiser kind we emit, and the
//! converted models of ../shared/models/source, into exactly the graph we built.
//! Needs the `tract` feature (`cargo test -p beckon-weights --features tract`; CI runs it).
#![cfg(feature = "tract")]
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_weights::onnx::{Attr, Graph, IR_VERSION, OPSET};
use prost::Message;
use tract_onnx::pb::{attribute_proto::AttributeType, tensor_proto::DataType, ModelProto};

fn dims_of(v: &tract_onnx::pb::ValueInfoProto) -> Vec<i64> {
    let Some(tract_onnx::pb::type_proto::Value::TensorType(t)) = v.r#type.as_ref().and_then(|t| t.value.as_ref()) else {
        panic!("not a tensor")
    };
    t.shape
        .as_ref()
        .unwrap()
        .dim
        .iter()
        .map(|d| match d.value {
            Some(tract_onnx::pb::tensor_shape_proto::dimension::Value::DimValue(v)) => v,
            _ => panic!("symbolic dim"),
        })
        .collect()
}

#[test]
fn tract_decodes_the_graph_we_wrote() {
    let mut g = Graph::default();
    let x = g.input("x", &[1, 3, 4]);
    let w = g.constant("w", &[3, 2], vec![1.0, -2.5, 3.25, f32::MIN_POSITIVE, 0.0, 1e9]);
    let shape = g.ints("shape", &[1, -1, 7]);
    let attrs = vec![Attr::Int("axis", -1), Attr::Ints("perm", vec![0, 2, 1]), Attr::Float("alpha", 0.125), Attr::Str("mode", "nearest")];
    let y = g.node("Transpose", &[&x], attrs, vec![1, 4, 3]);
    let z = g.node("MatMul", &[&y, &w], vec![], vec![1, 4, 2]);
    let r = g.node("Reshape", &[&z, &shape], vec![], vec![1, 8]);
    g.output("out", &r);
    let bytes = g.encode("probe", "a doc string");

    let m = ModelProto::decode(bytes.as_slice()).unwrap();
    assert_eq!(m.ir_version, IR_VERSION);
    assert_eq!((m.opset_import.len(), m.opset_import[0].domain.as_str(), m.opset_import[0].version), (1, "", OPSET));
    assert_eq!(m.producer_name, "beckon");
    let graph = m.graph.unwrap();
    assert_eq!((graph.name.as_str(), graph.doc_string.as_str()), ("probe", "a doc string"));
    let ops: Vec<&str> = graph.node.iter().map(|n| n.op_type.as_str()).collect();
    assert_eq!(ops, ["Transpose", "MatMul", "Reshape", "Identity"]);
    assert_eq!(graph.node[1].input, vec![y.clone(), w.clone()]);
    assert_eq!(graph.node[3].output, vec!["out".to_owned()]);
    let a = &graph.node[0].attribute;
    assert_eq!((a[0].name.as_str(), a[0].r#type(), a[0].i), ("axis", AttributeType::Int, -1));
    assert_eq!((a[1].name.as_str(), a[1].r#type(), a[1].ints.clone()), ("perm", AttributeType::Ints, vec![0, 2, 1]));
    assert_eq!((a[2].name.as_str(), a[2].r#type(), a[2].f), ("alpha", AttributeType::Float, 0.125));
    assert_eq!((a[3].name.as_str(), a[3].r#type(), a[3].s.clone()), ("mode", AttributeType::String, b"nearest".to_vec()));
    let init = &graph.initializer;
    assert_eq!((init[0].name.as_str(), init[0].dims.clone(), init[0].data_type), (w.as_str(), vec![3, 2], DataType::Float as i32));
    let floats: Vec<f32> = init[0].raw_data.chunks(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    assert_eq!(floats, vec![1.0, -2.5, 3.25, f32::MIN_POSITIVE, 0.0, 1e9]);
    assert_eq!((init[1].name.as_str(), init[1].dims.clone(), init[1].data_type), (shape.as_str(), vec![3], DataType::Int64 as i32));
    let ints: Vec<i64> = init[1].raw_data.chunks(8).map(|c| i64::from_le_bytes(c.try_into().unwrap())).collect();
    assert_eq!(ints, vec![1, -1, 7]);
    assert_eq!((graph.input[0].name.as_str(), dims_of(&graph.input[0])), ("x", vec![1, 3, 4]));
    assert_eq!((graph.output[0].name.as_str(), dims_of(&graph.output[0])), ("out", vec![1, 8]));
}

#[test]
fn the_converted_models_decode_to_a_connected_graph() {
    let source = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/models/source");
    if !source.is_dir() {
        assert!(std::env::var_os("CI").is_none(), "CI needs ../shared/models/source");
        return;
    }
    let mut checked = 0;
    for entry in std::fs::read_dir(&source).unwrap() {
        let path = entry.unwrap().path();
        let bytes = std::fs::read(&path).unwrap();
        let onnx = match path.extension().and_then(|e| e.to_str()) {
            Some("pt") => beckon_weights::yolo_pose_to_onnx(&bytes, 320, 320),
            Some("hdf5") | Some("h5") => beckon_weights::keras_to_onnx(&bytes),
            Some("tflite") => beckon_weights::tflite_to_onnx(&bytes),
            _ => continue,
        };
        let onnx = onnx.unwrap();
        let m = ModelProto::decode(onnx.as_slice()).unwrap();
        let graph = m.graph.unwrap();
        // Every node input is a graph input, an initialiser or an earlier node's output (an
        // empty name is ONNX's omitted optional input, as Resize's `roi`).
        let mut known: std::collections::HashSet<String> = graph.input.iter().map(|i| i.name.clone()).collect();
        known.extend(graph.initializer.iter().map(|t| t.name.clone()));
        for n in &graph.node {
            for i in &n.input {
                assert!(i.is_empty() || known.contains(i), "{}: node {} reads {i}, defined nowhere before", path.display(), n.name);
            }
            known.extend(n.output.iter().cloned());
        }
        for o in &graph.output {
            assert!(known.contains(&o.name), "{}: output {}", path.display(), o.name);
        }
        checked += 1;
    }
    assert!(checked >= 3, "YOLO-pose, the emotion model and BlazeFace ({checked})");
}
