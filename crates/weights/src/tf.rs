//! What Keras and TFLite share: TensorFlow's SAME/VALID padding, its kernel layouts, and the
//! convolution and max-pool nodes that follow from them (NCHW inside the ONNX graph).

use crate::onnx::{Attr, Graph};
use crate::WeightsError;

/// TensorFlow padding on one axis of length `len`, kernel `k`, stride `s`: VALID pads nothing;
/// SAME gives ceil(len / s) outputs with the odd padded pixel after. Returns (out, before, after).
pub fn padding(len: usize, k: usize, s: usize, same: bool) -> (usize, usize, usize) {
    if same {
        let out = len.div_ceil(s);
        let total = ((out - 1) * s + k).saturating_sub(len);
        (out, total / 2, total - total / 2)
    } else {
        (len.saturating_sub(k) / s + 1, 0, 0)
    }
}

/// A 4-D tensor with its axes permuted: output axis `i` is input axis `perm[i]`.
pub fn permute(shape: [usize; 4], data: &[f32], perm: [usize; 4]) -> (Vec<usize>, Vec<f32>) {
    let out_shape: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
    let stride_in = [shape[1] * shape[2] * shape[3], shape[2] * shape[3], shape[3], 1];
    let mut out = Vec::with_capacity(data.len());
    for a in 0..out_shape[0] {
        for b in 0..out_shape[1] {
            for c in 0..out_shape[2] {
                for d in 0..out_shape[3] {
                    let idx = [a, b, c, d];
                    let src: usize = (0..4).map(|i| idx[i] * stride_in[perm[i]]).sum();
                    out.push(data[src]);
                }
            }
        }
    }
    (out_shape, out)
}

/// A convolution with TensorFlow padding: `x` `[N, C, H, W]`, weights OIHW, `group` groups.
pub fn conv(
    g: &mut Graph,
    x: &str,
    weights: (Vec<usize>, Vec<f32>),
    bias: Vec<f32>,
    strides: [usize; 2],
    same: bool,
    group: usize,
) -> Result<String, WeightsError> {
    let (ws, w) = weights;
    let s = g.shape(x).to_vec();
    if s.len() != 4 || ws.len() != 4 || ws.contains(&0) || strides.contains(&0) || bias.len() != ws[0] || group == 0 {
        return Err(WeightsError::Layout(format!("convolution of a {s:?} input with a {ws:?} kernel, stride {strides:?}")));
    }
    let (oh, t, b) = padding(s[2], ws[2], strides[0], same);
    let (ow, l, r) = padding(s[3], ws[3], strides[1], same);
    let o = ws[0];
    let wn = g.constant("w", &ws, w);
    let bn = g.constant("b", &[o], bias);
    Ok(g.node(
        "Conv",
        &[x, &wn, &bn],
        vec![
            Attr::Ints("kernel_shape", vec![ws[2] as i64, ws[3] as i64]),
            Attr::Ints("strides", vec![strides[0] as i64, strides[1] as i64]),
            Attr::Ints("pads", vec![t as i64, l as i64, b as i64, r as i64]),
            Attr::Int("group", group as i64),
        ],
        vec![s[0], o, oh, ow],
    ))
}

/// Max pooling with TensorFlow padding (ONNX MaxPool ignores padded cells, as SAME does).
pub fn max_pool(g: &mut Graph, x: &str, kernel: [usize; 2], strides: [usize; 2], same: bool) -> Result<String, WeightsError> {
    let s = g.shape(x).to_vec();
    if s.len() != 4 || kernel.contains(&0) || strides.contains(&0) {
        return Err(WeightsError::Layout(format!("max pool of a {s:?} input, kernel {kernel:?}, stride {strides:?}")));
    }
    let (oh, t, b) = padding(s[2], kernel[0], strides[0], same);
    let (ow, l, r) = padding(s[3], kernel[1], strides[1], same);
    Ok(g.node(
        "MaxPool",
        &[x],
        vec![
            Attr::Ints("kernel_shape", vec![kernel[0] as i64, kernel[1] as i64]),
            Attr::Ints("strides", vec![strides[0] as i64, strides[1] as i64]),
            Attr::Ints("pads", vec![t as i64, l as i64, b as i64, r as i64]),
        ],
        vec![s[0], s[1], oh, ow],
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensorflow_same_padding_puts_the_odd_pixel_after() {
        // 64 wide, 3x3 pool, stride 2: out 32, one padded column, after.
        assert_eq!(padding(64, 3, 2, true), (32, 0, 1));
        // 1x1 stride 2 on 62: out 31, no padding.
        assert_eq!(padding(62, 1, 2, true), (31, 0, 0));
        // 5x5 stride 2 on 128 (BlazeFace's first conv): out 64, 1 before, 2 after.
        assert_eq!(padding(128, 5, 2, true), (64, 1, 2));
        assert_eq!(padding(30, 3, 1, true), (30, 1, 1));
        assert_eq!(padding(64, 3, 1, false), (62, 0, 0));
    }

    #[test]
    fn kernels_move_from_hwio_to_oihw() {
        // h=1, w=2, i=1, o=2: HWIO element (0, x, 0, o) = 10 x + o.
        let w = [0.0, 1.0, 10.0, 11.0];
        let (s, t) = permute([1, 2, 1, 2], &w, [3, 2, 0, 1]);
        assert_eq!(s, vec![2, 1, 1, 2]);
        assert_eq!(t, vec![0.0, 10.0, 1.0, 11.0]);
        // And back: OIHW -> HWIO is the inverse permutation.
        let (s2, t2) = permute([2, 1, 1, 2], &t, [2, 3, 1, 0]);
        assert_eq!((s2, t2), (vec![1, 2, 1, 2], w.to_vec()));
    }
}
