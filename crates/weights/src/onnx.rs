//! A minimal ONNX writer: protobuf encoding of a `ModelProto` with one graph of f32/i64
//! initialisers and nodes. Only what our converters emit is encodable; field numbers follow
//! `onnx.proto` (IR version 8, opset 17).

use std::collections::HashMap;

/// The ONNX IR version written (ONNX 1.13+, opset 17).
pub const IR_VERSION: i64 = 8;
/// The default-domain opset the graphs are written against.
pub const OPSET: i64 = 17;

/// A node attribute.
#[derive(Debug, Clone)]
pub enum Attr {
    /// An `INT` attribute.
    Int(&'static str, i64),
    /// An `INTS` attribute.
    Ints(&'static str, Vec<i64>),
    /// A `FLOAT` attribute.
    Float(&'static str, f32),
    /// A `STRING` attribute.
    Str(&'static str, &'static str),
}

#[derive(Debug, Clone)]
struct Node {
    op: &'static str,
    name: String,
    inputs: Vec<String>,
    outputs: Vec<String>,
    attrs: Vec<Attr>,
}

#[derive(Debug, Clone)]
enum TensorData {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

#[derive(Debug, Clone)]
struct Initializer {
    name: String,
    dims: Vec<usize>,
    data: TensorData,
}

/// A graph under construction. Tensor names are made unique by the builder; every value's
/// shape is tracked so converters can compute reshapes statically.
#[derive(Debug, Default)]
pub struct Graph {
    nodes: Vec<Node>,
    initializers: Vec<Initializer>,
    inputs: Vec<(String, Vec<usize>)>,
    outputs: Vec<(String, Vec<usize>)>,
    shapes: HashMap<String, Vec<usize>>,
    next: usize,
}

impl Graph {
    fn fresh(&mut self, base: &str) -> String {
        self.next += 1;
        format!("{base}_{}", self.next)
    }

    /// Declares a graph input of f32 elements.
    pub fn input(&mut self, name: &str, dims: &[usize]) -> String {
        self.inputs.push((name.to_owned(), dims.to_vec()));
        self.shapes.insert(name.to_owned(), dims.to_vec());
        name.to_owned()
    }

    /// An f32 constant; `data.len()` must equal the product of `dims`.
    pub fn constant(&mut self, base: &str, dims: &[usize], data: Vec<f32>) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let name = self.fresh(base);
        self.shapes.insert(name.clone(), dims.to_vec());
        self.initializers.push(Initializer { name: name.clone(), dims: dims.to_vec(), data: TensorData::F32(data) });
        name
    }

    /// A 1-D i64 constant (shapes, split sizes).
    pub fn ints(&mut self, base: &str, data: &[i64]) -> String {
        let name = self.fresh(base);
        self.shapes.insert(name.clone(), vec![data.len()]);
        self.initializers.push(Initializer { name: name.clone(), dims: vec![data.len()], data: TensorData::I64(data.to_vec()) });
        name
    }

    /// The tracked shape of a value.
    pub fn shape(&self, name: &str) -> &[usize] {
        self.shapes.get(name).map(Vec::as_slice).unwrap_or(&[])
    }

    /// Adds a node with one output of the given shape.
    pub fn node(&mut self, op: &'static str, inputs: &[&str], attrs: Vec<Attr>, out_shape: Vec<usize>) -> String {
        self.node_n(op, inputs, attrs, vec![out_shape]).remove(0)
    }

    /// Adds a node with one output per given shape.
    pub fn node_n(&mut self, op: &'static str, inputs: &[&str], attrs: Vec<Attr>, out_shapes: Vec<Vec<usize>>) -> Vec<String> {
        let name = self.fresh(op);
        let outputs: Vec<String> = (0..out_shapes.len()).map(|i| format!("{name}:{i}")).collect();
        for (o, s) in outputs.iter().zip(out_shapes) {
            self.shapes.insert(o.clone(), s);
        }
        self.nodes.push(Node { op, name, inputs: inputs.iter().map(|s| (*s).to_owned()).collect(), outputs: outputs.clone(), attrs });
        outputs
    }

    /// Names `value` as a graph output (through an Identity node, so the name is exact).
    pub fn output(&mut self, name: &str, value: &str) {
        let dims = self.shape(value).to_vec();
        self.nodes.push(Node {
            op: "Identity",
            name: format!("{name}_identity"),
            inputs: vec![value.to_owned()],
            outputs: vec![name.to_owned()],
            attrs: Vec::new(),
        });
        self.outputs.push((name.to_owned(), dims));
    }

    /// The serialised `ModelProto`.
    pub fn encode(&self, graph_name: &str, doc: &str) -> Vec<u8> {
        let mut graph = Vec::new();
        for n in &self.nodes {
            let mut node = Vec::new();
            for i in &n.inputs {
                bytes_field(&mut node, 1, i.as_bytes());
            }
            for o in &n.outputs {
                bytes_field(&mut node, 2, o.as_bytes());
            }
            bytes_field(&mut node, 3, n.name.as_bytes());
            bytes_field(&mut node, 4, n.op.as_bytes());
            for a in &n.attrs {
                bytes_field(&mut node, 5, &attribute(a));
            }
            bytes_field(&mut graph, 1, &node);
        }
        bytes_field(&mut graph, 2, graph_name.as_bytes());
        for t in &self.initializers {
            bytes_field(&mut graph, 5, &tensor(t));
        }
        bytes_field(&mut graph, 10, doc.as_bytes());
        for (name, dims) in &self.inputs {
            bytes_field(&mut graph, 11, &value_info(name, dims));
        }
        for (name, dims) in &self.outputs {
            bytes_field(&mut graph, 12, &value_info(name, dims));
        }
        let mut model = Vec::new();
        varint_field(&mut model, 1, IR_VERSION as u64);
        bytes_field(&mut model, 2, b"beckon");
        bytes_field(&mut model, 3, env!("CARGO_PKG_VERSION").as_bytes());
        bytes_field(&mut model, 7, &graph);
        let mut opset = Vec::new();
        bytes_field(&mut opset, 1, b"");
        varint_field(&mut opset, 2, OPSET as u64);
        bytes_field(&mut model, 8, &opset);
        model
    }
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, (u64::from(field) << 3) | u64::from(wire));
}

fn varint_field(out: &mut Vec<u8>, field: u32, v: u64) {
    key(out, field, 0);
    varint(out, v);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    key(out, field, 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn attribute(a: &Attr) -> Vec<u8> {
    // AttributeProto: name 1, f 2, i 3, s 4, ints 8, type 20 (FLOAT 1, INT 2, STRING 3, INTS 7).
    let mut out = Vec::new();
    match a {
        Attr::Int(name, v) => {
            bytes_field(&mut out, 1, name.as_bytes());
            varint_field(&mut out, 3, *v as u64);
            varint_field(&mut out, 20, 2);
        }
        Attr::Ints(name, vs) => {
            bytes_field(&mut out, 1, name.as_bytes());
            for v in vs {
                varint_field(&mut out, 8, *v as u64);
            }
            varint_field(&mut out, 20, 7);
        }
        Attr::Float(name, v) => {
            bytes_field(&mut out, 1, name.as_bytes());
            key(&mut out, 2, 5);
            out.extend_from_slice(&v.to_le_bytes());
            varint_field(&mut out, 20, 1);
        }
        Attr::Str(name, v) => {
            bytes_field(&mut out, 1, name.as_bytes());
            bytes_field(&mut out, 4, v.as_bytes());
            varint_field(&mut out, 20, 3);
        }
    }
    out
}

fn tensor(t: &Initializer) -> Vec<u8> {
    // TensorProto: dims 1, data_type 2 (FLOAT 1, INT64 7), name 8, raw_data 9 (little-endian).
    let mut out = Vec::new();
    for &d in &t.dims {
        varint_field(&mut out, 1, d as u64);
    }
    let (kind, raw): (u64, Vec<u8>) = match &t.data {
        TensorData::F32(v) => (1, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        TensorData::I64(v) => (7, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
    };
    varint_field(&mut out, 2, kind);
    bytes_field(&mut out, 8, t.name.as_bytes());
    bytes_field(&mut out, 9, &raw);
    out
}

fn value_info(name: &str, dims: &[usize]) -> Vec<u8> {
    // ValueInfoProto{name 1, type 2: TypeProto{tensor_type 1: {elem_type 1, shape 2: {dim 1: {dim_value 1}}}}}
    let mut shape = Vec::new();
    for &d in dims {
        let mut dim = Vec::new();
        varint_field(&mut dim, 1, d as u64);
        bytes_field(&mut shape, 1, &dim);
    }
    let mut tensor_type = Vec::new();
    varint_field(&mut tensor_type, 1, 1);
    bytes_field(&mut tensor_type, 2, &shape);
    let mut type_proto = Vec::new();
    bytes_field(&mut type_proto, 1, &tensor_type);
    let mut out = Vec::new();
    bytes_field(&mut out, 1, name.as_bytes());
    bytes_field(&mut out, 2, &type_proto);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_follow_the_protobuf_encoding() {
        // Protobuf's documented examples: 1 -> 01, 150 -> 96 01, 300 -> ac 02.
        for (v, want) in [(1u64, vec![1u8]), (150, vec![0x96, 1]), (300, vec![0xac, 2])] {
            let mut out = Vec::new();
            varint(&mut out, v);
            assert_eq!(out, want);
        }
        // A negative int64 attribute is ten bytes (two's complement as u64).
        let mut out = Vec::new();
        varint(&mut out, (-1i64) as u64);
        assert_eq!(out.len(), 10);
    }

    #[test]
    fn node_outputs_get_unique_names_and_shapes() {
        let mut g = Graph::default();
        let x = g.input("x", &[1, 3]);
        let a = g.node("Sigmoid", &[&x], vec![], vec![1, 3]);
        let b = g.node("Sigmoid", &[&a], vec![], vec![1, 3]);
        assert_ne!(a, b);
        assert_eq!(g.shape(&b), &[1, 3]);
        g.output("y", &b);
        let bytes = g.encode("t", "");
        // ModelProto starts with ir_version (field 1, varint) = 8.
        assert_eq!(&bytes[..2], &[0x08, IR_VERSION as u8]);
    }
}
