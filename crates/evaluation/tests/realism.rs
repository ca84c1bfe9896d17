//! The real-vs-synthetic score: it must call one distribution against itself a coin toss, tell a
//! different one apart, and — split by session — keep every session on one side.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_evaluation::realism::{realism, split_windows, RealismSplit};
use beckon_features::WINDOW_LEN;
use beckon_models::{SplitMix64, RVAE_FRAME, RVAE_WINDOW};

/// `n` windows of a random walk per value with steps of `step` (standardised-looking).
fn walks(n: usize, step: f32, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let mut u = || (rng.next_u64() >> 11) as f32 / (1u64 << 53) as f32 - 0.5;
    let mut out = Vec::with_capacity(n * RVAE_WINDOW);
    for _ in 0..n {
        let mut x: Vec<f32> = (0..RVAE_FRAME).map(|_| u()).collect();
        for _ in 0..WINDOW_LEN {
            x.iter_mut().for_each(|v| *v += step * u());
            out.extend_from_slice(&x);
        }
    }
    out
}

#[test]
fn same_source_is_a_coin_toss_and_a_different_one_is_not() {
    let real = walks(400, 0.5, 1);
    let same = realism(&real, &walks(400, 0.5, 2), 10, 3, RealismSplit::Windows).unwrap();
    assert!(same.discriminative_score < 0.1, "{same:?}");
    // The same paths moved by half their spread.
    let shifted: Vec<f32> = walks(400, 0.5, 2).iter().map(|v| v + 0.5).collect();
    let other = realism(&real, &shifted, 10, 3, RealismSplit::Windows).unwrap();
    assert!(other.accuracy > 0.9, "{other:?}");
    assert_eq!(other.windows_per_class, 400);
}

#[test]
fn a_session_split_keeps_each_session_on_one_side() {
    // 40 sessions of 1..=20 windows each.
    let groups: Vec<usize> = (0..40).flat_map(|g| std::iter::repeat_n(g, 1 + g % 20)).collect();
    let n_real = groups.len();
    let (train, test) = split_windows(n_real, 2 * n_real, RealismSplit::Groups(&groups), 5).unwrap();
    let sessions =
        |items: &[(bool, usize)]| -> std::collections::HashSet<usize> { items.iter().filter(|i| i.0).map(|i| groups[i.1]).collect() };
    assert!(sessions(&train).is_disjoint(&sessions(&test)));
    let real_test = test.iter().filter(|i| i.0).count();
    assert_eq!(test.len(), 2 * real_test, "balanced test set");
    assert!(real_test * 5 >= n_real && real_test * 5 < n_real + 5 * 20, "{real_test} of {n_real}");
    // As many real as synthetic windows overall, each used once.
    let all: Vec<_> = train.iter().chain(&test).collect();
    assert_eq!(all.iter().filter(|i| i.0).count(), n_real);
    assert_eq!(all.len(), 2 * n_real);
    assert_eq!(split_windows(n_real, 2 * n_real, RealismSplit::Groups(&groups), 5).unwrap(), (train.clone(), test.clone()), "seeded");
    assert!(split_windows(n_real, n_real, RealismSplit::Groups(&groups[1..]), 5).is_err(), "one id per real window");
    // The random split mixes sessions.
    let (tr, te) = split_windows(n_real, n_real, RealismSplit::Windows, 5).unwrap();
    assert!(!sessions(&tr).is_disjoint(&sessions(&te)));
}

/// Real-looking windows: random-walk coordinates, confidences near 1, keypoint 0 lost (at the
/// origin, confidence ~0) in one 3-frame run of every 10, emotion present.
fn tracks(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let mut out = vec![0f32; n * RVAE_WINDOW];
    for (w, win) in out.chunks_exact_mut(RVAE_WINDOW).enumerate() {
        let start = w % 10;
        let mut walk: Vec<f32> = (0..34).map(|_| rng.normal() as f32).collect();
        for (t, f) in win.chunks_exact_mut(RVAE_FRAME).enumerate() {
            for k in 0..17 {
                walk[2 * k] += 0.3 * rng.normal() as f32;
                walk[2 * k + 1] += 0.3 * rng.normal() as f32;
                if k == 0 && (start..start + 3).contains(&(t % 10)) {
                    (f[3 * k], f[3 * k + 1], f[3 * k + 2]) = (-2.0, -2.0, 0.02 * rng.open_unit() as f32);
                } else {
                    (f[3 * k], f[3 * k + 1], f[3 * k + 2]) = (walk[2 * k], walk[2 * k + 1], 1.0 - 0.02 * rng.open_unit() as f32);
                }
            }
            f[51] = 0.8;
            f[52] = 0.2;
        }
    }
    out
}

/// What a decoder of conditional means makes of them: each value's window mean, every frame.
fn means(real: &[f32]) -> Vec<f32> {
    let mut out = real.to_vec();
    for (o, r) in out.chunks_exact_mut(RVAE_WINDOW).zip(real.chunks_exact(RVAE_WINDOW)) {
        for j in 0..51 {
            let m = (0..WINDOW_LEN).map(|t| r[t * RVAE_FRAME + j]).sum::<f32>() / WINDOW_LEN as f32;
            (0..WINDOW_LEN).for_each(|t| o[t * RVAE_FRAME + j] = m);
        }
    }
    out
}

#[test]
fn the_observation_model_makes_means_harder_to_tell_from_real_windows() {
    use beckon_models::rvae_sampler::{ObservationSampler, SamplerParts};
    let real = tracks(800, 1);
    // Fitted on one set of real windows and their "reconstructions", applied to the means of
    // another set.
    let sampler = ObservationSampler::fit(&real, &means(&real), SamplerParts::ALL).unwrap();
    let other = tracks(800, 2);
    let smooth = means(&other);
    let mut drawn = smooth.clone();
    sampler.apply(&mut drawn, 5);
    let of_means = realism(&real, &smooth, 30, 3, RealismSplit::Windows).unwrap();
    let of_draws = realism(&real, &drawn, 30, 3, RealismSplit::Windows).unwrap();
    eprintln!("means {:.3}, draws {:.3}", of_means.accuracy, of_draws.accuracy);
    // Measured: 0.875 and 0.509.
    assert!(of_means.accuracy > 0.8, "{of_means:?}");
    assert!(of_draws.accuracy < 0.65, "means {of_means:?}, draws {of_draws:?}");
}
