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
