//! Exact t-SNE (van der Maaten & Hinton, 2008) for a few thousand points: Gaussian affinities at
//! a fixed perplexity, Student-t similarities in 2-D, gradient descent with momentum, adaptive
//! gains and early exaggeration, as the reference implementation does. Seeded.

use beckon_models::SplitMix64;

/// Settings; the defaults are the reference implementation's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TsneConfig {
    /// Effective number of neighbours.
    pub perplexity: f64,
    /// Gradient steps.
    pub iterations: usize,
    /// Step size.
    pub learning_rate: f64,
    /// Seed of the initial layout.
    pub seed: u64,
}

impl Default for TsneConfig {
    fn default() -> Self {
        Self { perplexity: 30.0, iterations: 500, learning_rate: 200.0, seed: 0 }
    }
}

fn sq_dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum()
}

/// Embeds `points` (each `dims` long, row-major) in 2-D.
pub fn tsne(points: &[f32], dims: usize, cfg: &TsneConfig) -> Vec<[f64; 2]> {
    let n = points.len() / dims.max(1);
    if n < 2 {
        return vec![[0.0, 0.0]; n];
    }
    let row = |i: usize| &points[i * dims..(i + 1) * dims];
    let d2: Vec<f64> = (0..n * n).map(|k| sq_dist(row(k / n), row(k % n))).collect();

    // Per-point precision by bisection so that the conditional entropy matches log(perplexity).
    let target = cfg.perplexity.min((n - 1) as f64 / 3.0).max(1.0).ln();
    let mut p = vec![0f64; n * n];
    for i in 0..n {
        let (mut beta, mut lo, mut hi) = (1.0f64, 0.0f64, f64::INFINITY);
        let di = &d2[i * n..(i + 1) * n];
        let min_d = di.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, &d)| d).fold(f64::INFINITY, f64::min);
        for _ in 0..64 {
            let mut sum = 0.0;
            let mut weighted = 0.0;
            for (j, &dij) in di.iter().enumerate() {
                if j != i {
                    let w = (-(dij - min_d) * beta).exp();
                    sum += w;
                    weighted += w * (dij - min_d);
                }
            }
            let entropy = sum.ln() + beta * weighted / sum;
            if (entropy - target).abs() < 1e-5 {
                break;
            }
            if entropy > target {
                lo = beta;
                beta = if hi.is_finite() { (beta + hi) / 2.0 } else { beta * 2.0 };
            } else {
                hi = beta;
                beta = (beta + lo) / 2.0;
            }
        }
        let mut sum = 0.0;
        for j in 0..n {
            if j != i {
                let w = (-(di[j] - min_d) * beta).exp();
                p[i * n + j] = w;
                sum += w;
            }
        }
        for j in 0..n {
            p[i * n + j] /= sum.max(1e-300);
        }
    }
    // Symmetrise.
    let mut pj = vec![0f64; n * n];
    for i in 0..n {
        for j in 0..n {
            pj[i * n + j] = ((p[i * n + j] + p[j * n + i]) / (2.0 * n as f64)).max(1e-12);
        }
    }

    let mut rng = SplitMix64::new(cfg.seed);
    let mut gauss = || {
        // Box-Muller from two uniforms.
        let u1 = ((rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    };
    let mut y: Vec<[f64; 2]> = (0..n).map(|_| [gauss() * 1e-4, gauss() * 1e-4]).collect();
    let mut velocity = vec![[0f64; 2]; n];
    let mut gains = vec![[1f64; 2]; n];
    let mut num = vec![0f64; n * n];
    for it in 0..cfg.iterations {
        let exaggeration = if it < 100 { 12.0 } else { 1.0 };
        let momentum = if it < 250 { 0.5 } else { 0.8 };
        let mut z = 0.0;
        for i in 0..n {
            for j in 0..n {
                let v = if i == j { 0.0 } else { 1.0 / (1.0 + (y[i][0] - y[j][0]).powi(2) + (y[i][1] - y[j][1]).powi(2)) };
                num[i * n + j] = v;
                z += v;
            }
        }
        // All gradients from the current layout first, then one update.
        let grads: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let mut grad = [0f64; 2];
                for j in 0..n {
                    let q = (num[i * n + j] / z).max(1e-12);
                    let m = 4.0 * (exaggeration * pj[i * n + j] - q) * num[i * n + j];
                    grad[0] += m * (y[i][0] - y[j][0]);
                    grad[1] += m * (y[i][1] - y[j][1]);
                }
                grad
            })
            .collect();
        for i in 0..n {
            for k in 0..2 {
                let same_sign = (grads[i][k] > 0.0) == (velocity[i][k] > 0.0);
                gains[i][k] = if same_sign { (gains[i][k] * 0.8).max(0.01) } else { gains[i][k] + 0.2 };
                velocity[i][k] = momentum * velocity[i][k] - cfg.learning_rate * gains[i][k] * grads[i][k];
                y[i][k] += velocity[i][k];
            }
        }
        let mean = [y.iter().map(|p| p[0]).sum::<f64>() / n as f64, y.iter().map(|p| p[1]).sum::<f64>() / n as f64];
        for p in y.iter_mut() {
            p[0] -= mean[0];
            p[1] -= mean[1];
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separated_clusters_stay_separated() {
        // Two clusters of 30 points, 10 units apart in 5-D; t-SNE must keep them apart.
        let mut rng = SplitMix64::new(1);
        let mut pts = Vec::new();
        for c in 0..2 {
            for _ in 0..30 {
                for _ in 0..5 {
                    pts.push(c as f32 * 10.0 + rng.below(100) as f32 / 100.0);
                }
            }
        }
        let y = tsne(&pts, 5, &TsneConfig { iterations: 300, ..TsneConfig::default() });
        let centre = |r: std::ops::Range<usize>| {
            let k = r.len() as f64;
            let v: Vec<[f64; 2]> = y[r].to_vec();
            [v.iter().map(|p| p[0]).sum::<f64>() / k, v.iter().map(|p| p[1]).sum::<f64>() / k]
        };
        let (a, b) = (centre(0..30), centre(30..60));
        let between = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let within = y[..30].iter().map(|p| ((p[0] - a[0]).powi(2) + (p[1] - a[1]).powi(2)).sqrt()).sum::<f64>() / 30.0;
        assert!(between > 3.0 * within, "between {between}, within {within}");
    }
}

#[cfg(test)]
mod stability_tests {
    use super::*;
    #[test]
    fn duplicates_and_outliers_stay_finite() {
        let mut rng = SplitMix64::new(2);
        let mut pts = Vec::new();
        for i in 0..200 {
            for _ in 0..10 {
                pts.push(if i < 100 { 0.5 } else { rng.below(1000) as f32 / 10.0 - 50.0 });
            }
        }
        let y = tsne(&pts, 10, &TsneConfig::default());
        let m = y.iter().map(|p| p[0].abs().max(p[1].abs())).fold(0.0, f64::max);
        assert!(m < 1000.0, "max coordinate {m}");
    }
}
