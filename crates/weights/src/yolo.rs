//! Ultralytics YOLO-pose checkpoint (`.pt`) -> ONNX graph, read from the module tree itself.
//!
//! The checkpoint pickles the whole `PoseModel` (every submodule's class, hyper-parameters and
//! fp16 tensors). We walk that tree, module by module, and emit the ops of each module's
//! `forward` in inference mode: Conv2d + BatchNorm folded into one Conv (as Ultralytics' export
//! does), SiLU as `x * sigmoid(x)`, and the Pose head with its DFL box decode, anchor grid and
//! keypoint decode inside the graph, so the output equals Ultralytics' ONNX export:
//! `output0` `[1, 56, N]` = cx, cy, w, h (letterbox pixels), person score, 17 x (x, y, visibility).
//!
//! One deliberate difference: the DFL softmax runs over the innermost axis (the export's runs
//! over axis 1 of `[1, 16, 4, N]`), which is the same arithmetic and lets tract take its fast path.

use beckon_formats::{read_torch, TorchCheckpoint, Value};

use crate::onnx::{Attr, Graph};
use crate::WeightsError;

fn layout(path: &str, what: impl std::fmt::Display) -> WeightsError {
    WeightsError::Layout(format!("{path}: {what}"))
}

/// The class name of a module object, without its Python module path.
fn class_of<'v>(m: &'v Value, path: &str) -> Result<&'v str, WeightsError> {
    match m {
        Value::Object { class, .. } => Ok(class.rsplit('.').next().unwrap_or(class)),
        other => Err(layout(path, format!("expected a module, found a {}", other.type_name()))),
    }
}

/// The submodules of `m`, in registration order, with their names.
fn children<'v>(m: &'v Value, path: &str) -> Result<Vec<(String, &'v Value)>, WeightsError> {
    match m.get("_modules") {
        Some(Value::Dict(items)) => {
            items.iter().map(|(k, v)| Ok((k.as_str().ok_or_else(|| layout(path, "module key is not a str"))?.to_owned(), v))).collect()
        }
        _ => Err(layout(path, "module has no `_modules`")),
    }
}

fn child<'v>(m: &'v Value, name: &str, path: &str) -> Result<&'v Value, WeightsError> {
    children(m, path)?
        .into_iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v)
        .ok_or_else(|| layout(path, format!("missing submodule `{name}`")))
}

fn int_attr(m: &Value, name: &str, path: &str) -> Result<i64, WeightsError> {
    m.get(name).and_then(Value::as_i64).ok_or_else(|| layout(path, format!("missing integer `{name}`")))
}

fn ints_attr(m: &Value, name: &str, path: &str) -> Result<Vec<i64>, WeightsError> {
    match m.get(name) {
        Some(Value::Int(i)) => Ok(vec![*i, *i]),
        Some(v) => v
            .as_seq()
            .and_then(|s| s.iter().map(Value::as_i64).collect::<Option<Vec<_>>>())
            .ok_or_else(|| layout(path, format!("`{name}` is not a tuple of ints"))),
        None => Err(layout(path, format!("missing `{name}`"))),
    }
}

fn level<'v>(list: &[(String, &'v Value)], i: usize, name: &str, path: &str) -> Result<&'v Value, WeightsError> {
    list.get(i).map(|(_, v)| *v).ok_or_else(|| layout(path, format!("{name} has no level {i}")))
}

struct Converter<'a> {
    ck: &'a TorchCheckpoint<'a>,
    g: Graph,
}

impl Converter<'_> {
    /// A tensor of `_parameters`/`_buffers`, as f32 with its shape; `None` when registered as None.
    fn tensor(&self, m: &Value, section: &str, name: &str, path: &str) -> Result<Option<crate::Weight>, WeightsError> {
        match m.get(section).and_then(|s| s.get(name)) {
            Some(Value::Tensor(t)) => {
                let data = self.ck.tensor_f32(t).map_err(|e| layout(path, format!("{name}: {e}")))?;
                Ok(Some((t.shape.clone(), data)))
            }
            Some(Value::None) => Ok(None),
            _ => Err(layout(path, format!("missing tensor `{name}`"))),
        }
    }

    fn required(&self, m: &Value, section: &str, name: &str, path: &str) -> Result<(Vec<usize>, Vec<f32>), WeightsError> {
        self.tensor(m, section, name, path)?.ok_or_else(|| layout(path, format!("`{name}` is None")))
    }

    /// A `torch.nn.Conv2d`, optionally with a BatchNorm2d folded in: `[1, C, H, W]` -> `[1, O, H', W']`.
    fn conv2d(&mut self, conv: &Value, bn: Option<&Value>, x: &str, path: &str) -> Result<String, WeightsError> {
        if class_of(conv, path)? != "Conv2d" {
            return Err(layout(path, format!("expected Conv2d, found {}", class_of(conv, path)?)));
        }
        let (wshape, mut w) = self.required(conv, "_parameters", "weight", path)?;
        let [o, _, kh, kw] = wshape[..] else { return Err(layout(path, "conv weight is not 4-D")) };
        if o == 0 || kh == 0 || kw == 0 {
            return Err(layout(path, "conv weight has an empty dimension"));
        }
        let mut b = self.tensor(conv, "_parameters", "bias", path)?.map(|(_, b)| b).unwrap_or_else(|| vec![0.0; o]);
        if let Some(bn) = bn {
            // Ultralytics' fuse_conv_and_bn: w' = w * g / sqrt(var + eps); b' = (b - mean) * g / sqrt(var + eps) + beta.
            let eps = bn.get("eps").and_then(Value::as_f64).ok_or_else(|| layout(path, "BatchNorm2d without eps"))? as f32;
            let (_, gamma) = self.required(bn, "_parameters", "weight", path)?;
            let (_, beta) = self.required(bn, "_parameters", "bias", path)?;
            let (_, mean) = self.required(bn, "_buffers", "running_mean", path)?;
            let (_, var) = self.required(bn, "_buffers", "running_var", path)?;
            if [gamma.len(), beta.len(), mean.len(), var.len()] != [o; 4] {
                return Err(layout(path, "BatchNorm2d size differs from the conv's output channels"));
            }
            let per = w.len() / o;
            for c in 0..o {
                let s = gamma[c] / (var[c] + eps).sqrt();
                w[c * per..(c + 1) * per].iter_mut().for_each(|v| *v *= s);
                b[c] = (b[c] - mean[c]) * s + beta[c];
            }
        }
        let stride = ints_attr(conv, "stride", path)?;
        let padding = ints_attr(conv, "padding", path)?;
        let dilation = ints_attr(conv, "dilation", path)?;
        if [stride.len(), padding.len(), dilation.len()] != [2, 2, 2]
            || stride.iter().chain(&dilation).any(|&v| v < 1)
            || padding.iter().any(|&v| v < 0)
        {
            return Err(layout(path, "conv stride, padding and dilation must be pairs (positive; padding >= 0)"));
        }
        let groups = int_attr(conv, "groups", path)?;
        let in_shape = self.g.shape(x).to_vec();
        let [n, _, h, wd] = in_shape[..] else { return Err(layout(path, "conv input is not 4-D")) };
        let out_dim = |len: usize, k: usize, i: usize| -> usize {
            let (s, p, d) = (stride[i] as usize, padding[i] as usize, dilation[i] as usize);
            (len + 2 * p).saturating_sub(d * (k - 1) + 1) / s + 1
        };
        let wname = self.g.constant("w", &wshape, w);
        let bname = self.g.constant("b", &[o], b);
        let out = vec![n, o, out_dim(h, kh, 0), out_dim(wd, kw, 1)];
        Ok(self.g.node(
            "Conv",
            &[x, &wname, &bname],
            vec![
                Attr::Ints("kernel_shape", vec![kh as i64, kw as i64]),
                Attr::Ints("strides", stride.clone()),
                Attr::Ints("pads", vec![padding[0], padding[1], padding[0], padding[1]]),
                Attr::Ints("dilations", dilation.clone()),
                Attr::Int("group", groups),
            ],
            out,
        ))
    }

    fn silu(&mut self, x: &str) -> String {
        let shape = self.g.shape(x).to_vec();
        let s = self.g.node("Sigmoid", &[x], vec![], shape.clone());
        self.g.node("Mul", &[x, &s], vec![], shape)
    }

    fn add(&mut self, a: &str, b: &str) -> String {
        let shape = self.g.shape(a).to_vec();
        self.g.node("Add", &[a, b], vec![], shape)
    }

    fn concat(&mut self, xs: &[String], axis: usize) -> String {
        let mut shape = self.g.shape(&xs[0]).to_vec();
        shape[axis] = xs.iter().map(|x| self.g.shape(x)[axis]).sum();
        let refs: Vec<&str> = xs.iter().map(String::as_str).collect();
        self.g.node("Concat", &refs, vec![Attr::Int("axis", axis as i64)], shape)
    }

    fn split(&mut self, x: &str, axis: usize, sizes: &[usize]) -> Vec<String> {
        let shape = self.g.shape(x).to_vec();
        let sizes_i64: Vec<i64> = sizes.iter().map(|&s| s as i64).collect();
        let split = self.g.ints("split", &sizes_i64);
        let outs = sizes
            .iter()
            .map(|&s| {
                let mut o = shape.clone();
                o[axis] = s;
                o
            })
            .collect();
        self.g.node_n("Split", &[x, &split], vec![Attr::Int("axis", axis as i64)], outs)
    }

    fn reshape(&mut self, x: &str, dims: &[usize]) -> String {
        let d: Vec<i64> = dims.iter().map(|&v| v as i64).collect();
        let s = self.g.ints("shape", &d);
        self.g.node("Reshape", &[x, &s], vec![], dims.to_vec())
    }

    fn transpose_last2(&mut self, x: &str) -> String {
        let mut shape = self.g.shape(x).to_vec();
        let r = shape.len();
        shape.swap(r - 1, r - 2);
        let mut perm: Vec<i64> = (0..r as i64).collect();
        perm.swap(r - 1, r - 2);
        self.g.node("Transpose", &[x], vec![Attr::Ints("perm", perm)], shape)
    }

    /// Any module of the tree, by class: the forward of each in Ultralytics' inference mode.
    fn module(&mut self, m: &Value, x: &str, path: &str) -> Result<String, WeightsError> {
        let class = class_of(m, path)?;
        let sub = |name: &str| format!("{path}.{name}");
        match class {
            "Conv" | "DWConv" => {
                let y = self.conv2d(child(m, "conv", path)?, Some(child(m, "bn", path)?), x, path)?;
                match class_of(child(m, "act", path)?, &sub("act"))? {
                    "SiLU" => Ok(self.silu(&y)),
                    "Identity" => Ok(y),
                    other => Err(layout(path, format!("activation {other} is not supported"))),
                }
            }
            "Conv2d" => self.conv2d(m, None, x, path),
            "Sequential" => {
                let mut y = x.to_owned();
                for (name, c) in children(m, path)? {
                    y = self.module(c, &y, &sub(&name))?;
                }
                Ok(y)
            }
            "Bottleneck" => {
                let y = self.module(child(m, "cv1", path)?, x, &sub("cv1"))?;
                let y = self.module(child(m, "cv2", path)?, &y, &sub("cv2"))?;
                let add = matches!(m.get("add"), Some(Value::Bool(true)));
                Ok(if add { self.add(x, &y) } else { y })
            }
            "C3k" | "C3" => {
                // cv3(cat(m(cv1(x)), cv2(x)))
                let a = self.module(child(m, "cv1", path)?, x, &sub("cv1"))?;
                let a = self.module(child(m, "m", path)?, &a, &sub("m"))?;
                let b = self.module(child(m, "cv2", path)?, x, &sub("cv2"))?;
                let y = self.concat(&[a, b], 1);
                self.module(child(m, "cv3", path)?, &y, &sub("cv3"))
            }
            "C3k2" | "C2f" => {
                // y = cv1(x).chunk(2); y += [m_i(y[-1])]; cv2(cat(y))
                let c = int_attr(m, "c", path)? as usize;
                let y = self.module(child(m, "cv1", path)?, x, &sub("cv1"))?;
                let mut ys = self.split(&y, 1, &[c, c]);
                for (name, block) in children(child(m, "m", path)?, &sub("m"))? {
                    let last = ys[ys.len() - 1].clone();
                    ys.push(self.module(block, &last, &sub(&format!("m.{name}")))?);
                }
                let y = self.concat(&ys, 1);
                self.module(child(m, "cv2", path)?, &y, &sub("cv2"))
            }
            "SPPF" => {
                let mut ys = vec![self.module(child(m, "cv1", path)?, x, &sub("cv1"))?];
                let pool = child(m, "m", path)?;
                for _ in 0..3 {
                    let last = ys[ys.len() - 1].clone();
                    ys.push(self.module(pool, &last, &sub("m"))?);
                }
                let y = self.concat(&ys, 1);
                self.module(child(m, "cv2", path)?, &y, &sub("cv2"))
            }
            "MaxPool2d" => {
                let k = int_attr(m, "kernel_size", path)?;
                let s = int_attr(m, "stride", path)?;
                let p = int_attr(m, "padding", path)?;
                if k < 1 || s < 1 || p < 0 || 2 * p >= k {
                    return Err(layout(path, "MaxPool2d kernel, stride or padding out of range"));
                }
                let shape = self.g.shape(x).to_vec();
                let [n, c, h, w] = shape[..] else { return Err(layout(path, "pool input is not 4-D")) };
                let od = |len: usize| (len + 2 * p as usize - k as usize) / s as usize + 1;
                Ok(self.g.node(
                    "MaxPool",
                    &[x],
                    vec![Attr::Ints("kernel_shape", vec![k, k]), Attr::Ints("strides", vec![s, s]), Attr::Ints("pads", vec![p, p, p, p])],
                    vec![n, c, od(h), od(w)],
                ))
            }
            "Upsample" => {
                let mode = m.get("mode").and_then(Value::as_str).unwrap_or("");
                let scale = m.get("scale_factor").and_then(Value::as_f64).unwrap_or(0.0);
                if mode != "nearest" || scale.fract() != 0.0 || scale < 1.0 {
                    return Err(layout(path, format!("Upsample mode {mode} x{scale} is not supported")));
                }
                let shape = self.g.shape(x).to_vec();
                let scales = self.g.constant("scales", &[4], vec![1.0, 1.0, scale as f32, scale as f32]);
                let f = scale as usize;
                // torch's nearest: src = floor(dst / scale) = ONNX asymmetric + floor.
                Ok(self.g.node(
                    "Resize",
                    &[x, "", &scales],
                    vec![
                        Attr::Str("mode", "nearest"),
                        Attr::Str("coordinate_transformation_mode", "asymmetric"),
                        Attr::Str("nearest_mode", "floor"),
                    ],
                    vec![shape[0], shape[1], shape[2] * f, shape[3] * f],
                ))
            }
            "C2PSA" => {
                let c = int_attr(m, "c", path)? as usize;
                let y = self.module(child(m, "cv1", path)?, x, &sub("cv1"))?;
                let ab = self.split(&y, 1, &[c, c]);
                let b = self.module(child(m, "m", path)?, &ab[1], &sub("m"))?;
                let y = self.concat(&[ab[0].clone(), b], 1);
                self.module(child(m, "cv2", path)?, &y, &sub("cv2"))
            }
            "PSABlock" => {
                let add = matches!(m.get("add"), Some(Value::Bool(true)));
                let a = self.module(child(m, "attn", path)?, x, &sub("attn"))?;
                let x = if add { self.add(x, &a) } else { a };
                let f = self.module(child(m, "ffn", path)?, &x, &sub("ffn"))?;
                Ok(if add { self.add(&x, &f) } else { f })
            }
            "Attention" => self.attention(m, x, path),
            other => Err(layout(path, format!("module {other} is not supported"))),
        }
    }

    /// Ultralytics' area attention over all positions: `[1, C, H, W]` -> `[1, C, H, W]`.
    fn attention(&mut self, m: &Value, x: &str, path: &str) -> Result<String, WeightsError> {
        let heads = int_attr(m, "num_heads", path)? as usize;
        let kd = int_attr(m, "key_dim", path)? as usize;
        let hd = int_attr(m, "head_dim", path)? as usize;
        let scale = m.get("scale").and_then(Value::as_f64).ok_or_else(|| layout(path, "missing `scale`"))? as f32;
        let shape = self.g.shape(x).to_vec();
        let [_, c, h, w] = shape[..] else { return Err(layout(path, "attention input is not 4-D")) };
        let n = h * w;
        let qkv = self.module(child(m, "qkv", path)?, x, &format!("{path}.qkv"))?;
        let qkv = self.reshape(&qkv, &[1, heads, 2 * kd + hd, n]);
        let qkv = self.split(&qkv, 2, &[kd, kd, hd]);
        let (q, k, v) = (&qkv[0], &qkv[1], &qkv[2]);
        let qt = self.transpose_last2(q);
        let attn = self.g.node("MatMul", &[&qt, k], vec![], vec![1, heads, n, n]);
        let s = self.g.constant("scale", &[1], vec![scale]);
        let attn = self.g.node("Mul", &[&attn, &s], vec![], vec![1, heads, n, n]);
        let attn = self.g.node("Softmax", &[&attn], vec![Attr::Int("axis", -1)], vec![1, heads, n, n]);
        let attn_t = self.transpose_last2(&attn);
        let y = self.g.node("MatMul", &[v, &attn_t], vec![], vec![1, heads, hd, n]);
        let y = self.reshape(&y, &[1, c, h, w]);
        let v_img = self.reshape(v, &[1, c, h, w]);
        let pe = self.module(child(m, "pe", path)?, &v_img, &format!("{path}.pe"))?;
        let y = self.add(&y, &pe);
        self.module(child(m, "proj", path)?, &y, &format!("{path}.proj"))
    }

    /// The Pose head on the feature maps `xs`: `[1, 4 + nc + 3 K, N]`.
    fn pose_head(&mut self, m: &Value, xs: &[String], (width, height): (usize, usize), path: &str) -> Result<String, WeightsError> {
        let nc = int_attr(m, "nc", path)? as usize;
        let reg_max = int_attr(m, "reg_max", path)? as usize;
        let nk = int_attr(m, "nk", path)? as usize;
        let (_, strides) = self.required(m, "_buffers", "stride", path).or_else(|_| {
            // Older checkpoints keep `stride` as a plain tensor attribute.
            match m.get("stride") {
                Some(Value::Tensor(t)) => Ok((t.shape.clone(), self.ck.tensor_f32(t).map_err(|e| layout(path, e))?)),
                _ => Err(layout(path, "Pose head without `stride`")),
            }
        })?;
        if strides.len() != xs.len() || !nk.is_multiple_of(3) {
            return Err(layout(path, "Pose head levels do not match its inputs"));
        }
        let (cv2, cv3, cv4) = (child(m, "cv2", path)?, child(m, "cv3", path)?, child(m, "cv4", path)?);
        let (cv2, cv3, cv4) = (children(cv2, path)?, children(cv3, path)?, children(cv4, path)?);
        let (mut boxes, mut classes, mut kpts) = (Vec::new(), Vec::new(), Vec::new());
        let (mut anchors_x, mut anchors_y, mut anchor_stride) = (Vec::new(), Vec::new(), Vec::new());
        for (i, x) in xs.iter().enumerate() {
            let b = self.module(level(&cv2, i, "cv2", path)?, x, &format!("{path}.cv2.{i}"))?;
            let c = self.module(level(&cv3, i, "cv3", path)?, x, &format!("{path}.cv3.{i}"))?;
            let k = self.module(level(&cv4, i, "cv4", path)?, x, &format!("{path}.cv4.{i}"))?;
            let shape = self.g.shape(x).to_vec();
            let (h, w) = (shape[2], shape[3]);
            if (h as f32 * strides[i]) as usize != height || (w as f32 * strides[i]) as usize != width {
                return Err(layout(path, format!("level {i}: {w} x {h} cells x stride {} != input {width} x {height}", strides[i])));
            }
            boxes.push(self.reshape(&b, &[1, 4 * reg_max, h * w]));
            classes.push(self.reshape(&c, &[1, nc, h * w]));
            kpts.push(self.reshape(&k, &[1, nk, h * w]));
            // make_anchors: cell centres, rows outer, columns inner.
            for y in 0..h {
                for xcell in 0..w {
                    anchors_x.push(xcell as f32 + 0.5);
                    anchors_y.push(y as f32 + 0.5);
                    anchor_stride.push(strides[i]);
                }
            }
        }
        let n = anchors_x.len();
        let boxes = self.concat(&boxes, 2);
        let classes = self.concat(&classes, 2);
        let kpts = self.concat(&kpts, 2);

        // DFL: expected bin of a softmax over reg_max bins, per side.
        let dfl = child(m, "dfl", path)?;
        let (_, bins) = self.required(child(dfl, "conv", &format!("{path}.dfl"))?, "_parameters", "weight", path)?;
        if bins.len() != reg_max {
            return Err(layout(path, "DFL conv does not have reg_max weights"));
        }
        let d = self.reshape(&boxes, &[1, 4, reg_max, n]);
        let d = self.transpose_last2(&d);
        let d = self.g.node("Softmax", &[&d], vec![Attr::Int("axis", -1)], vec![1, 4, n, reg_max]);
        let bins = self.g.constant("dfl_bins", &[reg_max, 1], bins);
        let d = self.g.node("MatMul", &[&d, &bins], vec![], vec![1, 4, n, 1]);
        let d = self.reshape(&d, &[1, 4, n]);

        // dist2bbox (xywh) in grid units, then times the stride.
        let mut anchors = anchors_x.clone();
        anchors.extend_from_slice(&anchors_y);
        let anchors_c = self.g.constant("anchors", &[1, 2, n], anchors);
        let stride_c = self.g.constant("strides", &[1, 1, n], anchor_stride.clone());
        let lr = self.split(&d, 1, &[2, 2]);
        let x1y1 = self.g.node("Sub", &[&anchors_c, &lr[0]], vec![], vec![1, 2, n]);
        let x2y2 = self.g.node("Add", &[&anchors_c, &lr[1]], vec![], vec![1, 2, n]);
        let sum = self.g.node("Add", &[&x1y1, &x2y2], vec![], vec![1, 2, n]);
        let two = self.g.constant("two", &[1], vec![2.0]);
        let cxy = self.g.node("Div", &[&sum, &two], vec![], vec![1, 2, n]);
        let wh = self.g.node("Sub", &[&x2y2, &x1y1], vec![], vec![1, 2, n]);
        let bbox = self.concat(&[cxy, wh], 1);
        let bbox = self.g.node("Mul", &[&bbox, &stride_c], vec![], vec![1, 4, n]);
        let classes = self.g.node("Sigmoid", &[&classes], vec![], vec![1, nc, n]);

        // Keypoints: (raw * 2 + anchor - 0.5) * stride; visibility sigmoid.
        let kk = nk / 3;
        let k = self.reshape(&kpts, &[1, kk, 3, n]);
        let parts = self.split(&k, 2, &[2, 1]);
        let mut shifted = anchors_x.iter().map(|a| a - 0.5).collect::<Vec<f32>>();
        shifted.extend(anchors_y.iter().map(|a| a - 0.5));
        let shifted = self.g.constant("anchors_shifted", &[2, n], shifted);
        let stride_k = self.g.constant("kpt_strides", &[1, n], anchor_stride);
        let xy = self.g.node("Mul", &[&parts[0], &two], vec![], vec![1, kk, 2, n]);
        let xy = self.g.node("Add", &[&xy, &shifted], vec![], vec![1, kk, 2, n]);
        let xy = self.g.node("Mul", &[&xy, &stride_k], vec![], vec![1, kk, 2, n]);
        let vis = self.g.node("Sigmoid", &[&parts[1]], vec![], vec![1, kk, 1, n]);
        let k = self.concat(&[xy, vis], 2);
        let k = self.reshape(&k, &[1, nk, n]);
        Ok(self.concat(&[bbox, classes, k], 1))
    }
}

/// Converts an Ultralytics YOLO-pose checkpoint to an ONNX model for `width` x `height` inputs
/// (each a multiple of the largest stride, 32): input `images` `[1, 3, height, width]`, output
/// `output0` `[1, 56, N]` with N = the anchors of the three levels (8400 at 640 x 640, 6300 at
/// 640 x 480).
pub fn yolo_pose_to_onnx(checkpoint: &[u8], width: usize, height: usize) -> Result<Vec<u8>, WeightsError> {
    for (side, v) in [("width", width), ("height", height)] {
        if v == 0 || !v.is_multiple_of(32) {
            return Err(WeightsError::Layout(format!("input {side} {v} is not a positive multiple of 32")));
        }
    }
    let ck = read_torch(checkpoint)?;
    let model = ck.root.get("model").ok_or_else(|| layout("checkpoint", "no `model` entry"))?;
    let task = model.get("task").and_then(Value::as_str).unwrap_or("");
    if task != "pose" {
        return Err(layout("model", format!("task is `{task}`, not `pose`")));
    }
    let mut c = Converter { ck: &ck, g: Graph::default() };
    let x = c.g.input("images", &[1, 3, height, width]);
    let layers = child(model, "model", "model")?;
    let mut outs: Vec<String> = Vec::new();
    let mut last = x;
    for (name, layer) in children(layers, "model.model")? {
        let path = format!("model.{name}");
        let from = |v: i64, outs: &[String], last: &str| -> Result<String, WeightsError> {
            if v == -1 {
                Ok(last.to_owned())
            } else {
                usize::try_from(v).ok().and_then(|i| outs.get(i).cloned()).ok_or_else(|| layout(&path, format!("input from layer {v}")))
            }
        };
        let sources: Vec<String> = match layer.get("f") {
            Some(Value::Int(v)) => vec![from(*v, &outs, &last)?],
            Some(Value::List(vs)) | Some(Value::Tuple(vs)) => {
                vs.iter().map(|v| from(v.as_i64().unwrap_or(i64::MIN), &outs, &last)).collect::<Result<_, _>>()?
            }
            _ => return Err(layout(&path, "layer has no `f` (its inputs)")),
        };
        let y = match class_of(layer, &path)? {
            "Concat" => {
                let d = int_attr(layer, "d", &path)? as usize;
                c.concat(&sources, d)
            }
            "Pose" => c.pose_head(layer, &sources, (width, height), &path)?,
            _ => c.module(layer, &sources[0], &path)?,
        };
        outs.push(y.clone());
        last = y;
    }
    c.g.output("output0", &last);
    // Squares keep the description they always had, so their files (and hashes) are unchanged.
    let input = if width == height { width.to_string() } else { format!("{width}x{height}") };
    let doc = format!("YOLO-pose converted by beckon-weights from an Ultralytics checkpoint; input {input}");
    Ok(c.g.encode("yolo_pose", &doc))
}
