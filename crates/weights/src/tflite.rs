//! TensorFlow Lite float model (`.tflite`, as `mediapipe` ships BlazeFace) -> ONNX graph.
//!
//! Ops supported: CONV_2D, DEPTHWISE_CONV_2D, ADD, RELU, MAX_POOL_2D, PAD, RESHAPE,
//! CONCATENATION, and DEQUANTIZE of fp16 constants (folded at conversion). TFLite is NHWC; the
//! graph keeps the input NHWC (as the file has it), runs convolutions NCHW, and goes back to NHWC
//! before a RESHAPE so that reshapes mean what they meant in TFLite. Outputs keep their names.

use std::collections::HashMap;

use beckon_formats::{read_tflite, TfliteModel, TfliteTable, TfliteType};

use crate::onnx::{Attr, Graph};
use crate::tf;
use crate::WeightsError;

// TFLite's BuiltinOperator codes.
const ADD: i64 = 0;
const CONCATENATION: i64 = 2;
const CONV_2D: i64 = 3;
const DEPTHWISE_CONV_2D: i64 = 4;
const DEQUANTIZE: i64 = 6;
const MAX_POOL_2D: i64 = 17;
const RELU: i64 = 19;
const RESHAPE: i64 = 22;
const PAD: i64 = 34;

fn layout(op: usize, what: impl std::fmt::Display) -> WeightsError {
    WeightsError::Layout(format!("tflite operator {op}: {what}"))
}

/// How a graph value is laid out.
#[derive(Debug, Clone)]
enum Val {
    /// A 4-D activation held NCHW in the graph (its TFLite shape is NHWC).
    Nchw(String),
    /// Any other activation, in TFLite's own layout.
    Plain(String),
    /// A constant, f32, TFLite shape.
    Const(Vec<usize>, Vec<f32>),
}

fn constant_data(t: &beckon_formats::TfliteTensor<'_>) -> Option<Vec<f32>> {
    match t.dtype {
        TfliteType::F32 if !t.data.is_empty() => {
            Some(t.data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
        }
        TfliteType::F16 if !t.data.is_empty() => {
            Some(t.data.chunks_exact(2).map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()).collect())
        }
        TfliteType::I32 if !t.data.is_empty() => {
            Some(t.data.chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32).collect())
        }
        _ => None,
    }
}

struct Converter<'a> {
    model: TfliteModel<'a>,
    g: Graph,
    vals: HashMap<usize, Val>,
}

impl Converter<'_> {
    fn val(&self, op: usize, i: i32) -> Result<Val, WeightsError> {
        usize::try_from(i)
            .ok()
            .and_then(|i| self.vals.get(&i))
            .cloned()
            .ok_or_else(|| layout(op, format!("input tensor {i} is not produced earlier")))
    }

    fn nchw(&mut self, op: usize, i: i32) -> Result<String, WeightsError> {
        match self.val(op, i)? {
            Val::Nchw(n) => Ok(n),
            Val::Plain(_) | Val::Const(..) => Err(layout(op, "expected a 4-D activation")),
        }
    }

    /// The value as a graph tensor in TFLite's layout (NCHW values are transposed back).
    fn plain(&mut self, op: usize, i: i32) -> Result<String, WeightsError> {
        match self.val(op, i)? {
            Val::Plain(n) => Ok(n),
            Val::Nchw(n) => {
                let s = self.g.shape(&n).to_vec();
                Ok(self.g.node("Transpose", &[&n], vec![Attr::Ints("perm", vec![0, 2, 3, 1])], vec![s[0], s[2], s[3], s[1]]))
            }
            Val::Const(shape, data) => Ok(self.g.constant("c", &shape, data)),
        }
    }

    fn constant(&self, op: usize, i: i32) -> Result<(Vec<usize>, Vec<f32>), WeightsError> {
        match self.val(op, i)? {
            Val::Const(s, d) => Ok((s, d)),
            _ => Err(layout(op, "expected a constant")),
        }
    }

    fn activation(&mut self, op: usize, x: String, fused: i64) -> Result<String, WeightsError> {
        let shape = self.g.shape(&x).to_vec();
        match fused {
            0 => Ok(x),
            1 => Ok(self.g.node("Relu", &[&x], vec![], shape)),
            3 => {
                let (lo, hi) = (self.g.constant("lo", &[], vec![0.0]), self.g.constant("hi", &[], vec![6.0]));
                Ok(self.g.node("Clip", &[&x, &lo, &hi], vec![], shape))
            }
            other => Err(layout(op, format!("fused activation {other} is not supported"))),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn conv(
        &mut self,
        op: usize,
        x: &str,
        w: (Vec<usize>, Vec<f32>),
        b: Vec<f32>,
        stride: [usize; 2],
        same: bool,
        group: usize,
    ) -> Result<String, WeightsError> {
        let s = self.g.shape(x);
        if s.len() != 4 || w.0.len() != 4 || b.len() != w.0[0] || stride.contains(&0) {
            return Err(layout(op, "convolution shapes do not fit"));
        }
        tf::conv(&mut self.g, x, w, b, stride, same, group).map_err(|e| layout(op, e))
    }

    fn options(&self, op: usize) -> Result<TfliteTable<'_>, WeightsError> {
        self.model.ops[op].options.ok_or_else(|| layout(op, "missing builtin options"))
    }

    fn run(&mut self) -> Result<(), WeightsError> {
        for (i, t) in self.model.tensors.iter().enumerate() {
            if let Some(d) = constant_data(t) {
                if d.len() == t.shape.iter().product::<usize>() {
                    self.vals.insert(i, Val::Const(t.shape.clone(), d));
                }
            }
        }
        for &i in &self.model.inputs.clone() {
            let t = &self.model.tensors[i];
            let [n, h, w, c] = t.shape[..] else { return Err(WeightsError::Layout("tflite: input is not NHWC".into())) };
            let x = self.g.input(&t.name.clone(), &[n, h, w, c]);
            let x = self.g.node("Transpose", &[&x], vec![Attr::Ints("perm", vec![0, 3, 1, 2])], vec![n, c, h, w]);
            self.vals.insert(i, Val::Nchw(x));
        }
        let tf = |e: beckon_formats::TfliteError| WeightsError::Layout(format!("tflite: {e}"));
        for k in 0..self.model.ops.len() {
            let op = self.model.ops[k].clone();
            let input = |j: usize| op.inputs.get(j).copied().ok_or_else(|| layout(k, format!("missing input {j}")));
            let out = *op.outputs.first().ok_or_else(|| layout(k, "no output"))?;
            let out = usize::try_from(out).map_err(|_| layout(k, "bad output index"))?;
            let y = match op.code {
                DEQUANTIZE => {
                    let (shape, data) = self.constant(k, input(0)?)?;
                    Val::Const(shape, data)
                }
                CONV_2D | DEPTHWISE_CONV_2D => {
                    let o = self.options(k)?;
                    let same = o.int(0, 1, true, 0).map_err(tf)? == 0;
                    let (sw, sh) = (o.int(1, 4, true, 1).map_err(tf)? as usize, o.int(2, 4, true, 1).map_err(tf)? as usize);
                    let (fused, dil) = if op.code == CONV_2D {
                        (o.int(3, 1, true, 0).map_err(tf)?, [o.int(4, 4, true, 1).map_err(tf)?, o.int(5, 4, true, 1).map_err(tf)?])
                    } else {
                        (o.int(4, 1, true, 0).map_err(tf)?, [o.int(5, 4, true, 1).map_err(tf)?, o.int(6, 4, true, 1).map_err(tf)?])
                    };
                    if dil != [1, 1] {
                        return Err(layout(k, "dilated convolutions are not supported"));
                    }
                    let x = self.nchw(k, input(0)?)?;
                    let (ws, w) = self.constant(k, input(1)?)?;
                    if ws.len() != 4 || ws.contains(&0) || ws.iter().product::<usize>() != w.len() {
                        return Err(layout(k, format!("kernel of shape {ws:?} is not 4-D")));
                    }
                    let bias = match op.inputs.get(2) {
                        Some(&b) if b >= 0 => self.constant(k, b)?.1,
                        _ => vec![0.0; if op.code == CONV_2D { ws[0] } else { ws[3] }],
                    };
                    let [a, kh, kw, d] = ws[..] else { return Err(layout(k, "kernel is not 4-D")) };
                    let (oihw, group) = if op.code == CONV_2D {
                        // OHWI -> OIHW.
                        (tf::permute([a, kh, kw, d], &w, [0, 3, 1, 2]), 1)
                    } else {
                        // [1, KH, KW, C * mult] -> [C * mult, 1, KH, KW], one group per input channel.
                        let cin = self.g.shape(&x).get(1).copied().unwrap_or(0);
                        (tf::permute([a, kh, kw, d], &w, [3, 0, 1, 2]), cin)
                    };
                    let y = self.conv(k, &x, oihw, bias, [sh, sw], same, group)?;
                    Val::Nchw(self.activation(k, y, fused)?)
                }
                ADD => {
                    let fused = match op.options {
                        Some(o) => o.int(0, 1, true, 0).map_err(tf)?,
                        None => 0,
                    };
                    let (a, b) = (self.val(k, input(0)?)?, self.val(k, input(1)?)?);
                    let (a, b, nchw) = match (a, b) {
                        (Val::Nchw(a), Val::Nchw(b)) => (a, b, true),
                        _ => (self.plain(k, input(0)?)?, self.plain(k, input(1)?)?, false),
                    };
                    let shape = self.g.shape(&a).to_vec();
                    let y = self.g.node("Add", &[&a, &b], vec![], shape);
                    let y = self.activation(k, y, fused)?;
                    if nchw {
                        Val::Nchw(y)
                    } else {
                        Val::Plain(y)
                    }
                }
                RELU => match self.val(k, input(0)?)? {
                    Val::Nchw(x) => Val::Nchw(self.activation(k, x, 1)?),
                    _ => {
                        let x = self.plain(k, input(0)?)?;
                        Val::Plain(self.activation(k, x, 1)?)
                    }
                },
                MAX_POOL_2D => {
                    let o = self.options(k)?;
                    let same = o.int(0, 1, true, 0).map_err(tf)? == 0;
                    let (sw, sh) = (o.int(1, 4, true, 1).map_err(tf)? as usize, o.int(2, 4, true, 1).map_err(tf)? as usize);
                    let (fw, fh) = (o.int(3, 4, true, 1).map_err(tf)? as usize, o.int(4, 4, true, 1).map_err(tf)? as usize);
                    let fused = o.int(5, 1, true, 0).map_err(tf)?;
                    let x = self.nchw(k, input(0)?)?;
                    if sw == 0 || sh == 0 {
                        return Err(layout(k, "zero stride"));
                    }
                    let y = tf::max_pool(&mut self.g, &x, [fh, fw], [sh, sw], same).map_err(|e| layout(k, e))?;
                    Val::Nchw(self.activation(k, y, fused)?)
                }
                PAD => {
                    let x = self.nchw(k, input(0)?)?;
                    let (ps, p) = self.constant(k, input(1)?)?;
                    if ps != [4, 2] {
                        return Err(layout(k, "paddings are not [4, 2]"));
                    }
                    // NHWC [[n0,n1],[h0,h1],[w0,w1],[c0,c1]] -> ONNX NCHW [n0,c0,h0,w0,n1,c1,h1,w1].
                    let v: Vec<i64> = p.iter().map(|&f| f as i64).collect();
                    let pads = [v[0], v[6], v[2], v[4], v[1], v[7], v[3], v[5]];
                    if pads.iter().any(|&q| q < 0) {
                        return Err(layout(k, "negative padding"));
                    }
                    let s = self.g.shape(&x).to_vec();
                    let shape = (0..4).map(|d| s[d] + (pads[d] + pads[d + 4]) as usize).collect();
                    let pn = self.g.ints("pads", &pads);
                    Val::Nchw(self.g.node("Pad", &[&x, &pn], vec![Attr::Str("mode", "constant")], shape))
                }
                RESHAPE => {
                    let x = self.plain(k, input(0)?)?;
                    let t = &self.model.tensors[out];
                    let dims = t.shape.clone();
                    if dims.iter().product::<usize>() != self.g.shape(&x).iter().product::<usize>() {
                        return Err(layout(k, "reshape changes the element count"));
                    }
                    let d: Vec<i64> = dims.iter().map(|&v| v as i64).collect();
                    let sn = self.g.ints("shape", &d);
                    Val::Plain(self.g.node("Reshape", &[&x, &sn], vec![], dims))
                }
                CONCATENATION => {
                    let o = self.options(k)?;
                    let axis = o.int(0, 4, true, 0).map_err(tf)?;
                    let fused = o.int(1, 1, true, 0).map_err(tf)?;
                    let parts = op.inputs.iter().map(|&i| self.plain(k, i)).collect::<Result<Vec<_>, _>>()?;
                    let mut shape = self.g.shape(&parts[0]).to_vec();
                    let rank = shape.len() as i64;
                    let axis = if axis < 0 { axis + rank } else { axis };
                    let a = usize::try_from(axis).ok().filter(|&a| a < shape.len()).ok_or_else(|| layout(k, "concat axis"))?;
                    shape[a] = parts.iter().map(|p| self.g.shape(p).get(a).copied().unwrap_or(0)).sum();
                    let refs: Vec<&str> = parts.iter().map(String::as_str).collect();
                    let y = self.g.node("Concat", &refs, vec![Attr::Int("axis", a as i64)], shape);
                    Val::Plain(self.activation(k, y, fused)?)
                }
                other => return Err(layout(k, format!("builtin operator {other} is not supported"))),
            };
            self.vals.insert(out, y);
        }
        for &o in &self.model.outputs.clone() {
            let name = self.model.tensors[o].name.clone();
            let v = self.plain(usize::MAX, o as i32)?;
            self.g.output(&name, &v);
        }
        Ok(())
    }
}

/// Converts a float (or fp16-weight) TFLite model with the ops above to ONNX.
pub fn tflite_to_onnx(bytes: &[u8]) -> Result<Vec<u8>, WeightsError> {
    let model = read_tflite(bytes).map_err(|e| WeightsError::Layout(format!("tflite: {e}")))?;
    let mut c = Converter { model, g: Graph::default(), vals: HashMap::new() };
    c.run()?;
    Ok(c.g.encode("tflite", "TFLite model converted by beckon-weights"))
}
