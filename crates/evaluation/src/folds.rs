//! Stratified group k-fold: every group (here, a session) in exactly one test fold, with folds as
//! close as possible in class balance. The assignment is scikit-learn's `StratifiedGroupKFold`
//! (shuffle=True): groups in a seeded random order, stably sorted by the spread of their class
//! counts (largest first), each given to the fold that keeps the per-class shares most even,
//! ties to the fold with fewer samples. The random order comes from our own generator, so the
//! folds are not those scikit-learn draws for the same seed number.

use beckon_models::SplitMix64;
use serde::{Deserialize, Serialize};

/// A group's class counts: `[negatives, positives]`.
pub type ClassCounts = [usize; 2];

/// Assigns each of `groups` to one of `k` folds; returns the fold index of each group.
pub fn stratified_group_k_fold(groups: &[ClassCounts], k: usize, seed: u64) -> Vec<usize> {
    let k = k.max(1);
    let total = [groups.iter().map(|g| g[0]).sum::<usize>().max(1) as f64, groups.iter().map(|g| g[1]).sum::<usize>().max(1) as f64];
    let mut order: Vec<usize> = (0..groups.len()).collect();
    SplitMix64::new(seed).shuffle(&mut order);
    let spread = |g: &ClassCounts| {
        // numpy's std over the two class counts (ddof 0) is half their difference.
        (g[0] as f64 - g[1] as f64).abs() / 2.0
    };
    order.sort_by(|&a, &b| spread(&groups[b]).total_cmp(&spread(&groups[a])));

    let mut per_fold = vec![[0usize; 2]; k];
    let mut assignment = vec![0usize; groups.len()];
    for g in order {
        let mut best: Option<(f64, usize, usize)> = None; // (evaluation, samples, fold)
        for fold in 0..k {
            per_fold[fold][0] += groups[g][0];
            per_fold[fold][1] += groups[g][1];
            // Mean over classes of the std over folds of each fold's share of that class.
            let mut eval = 0.0;
            for (c, t) in total.iter().enumerate() {
                let shares: Vec<f64> = per_fold.iter().map(|f| f[c] as f64 / t).collect();
                let mean = shares.iter().sum::<f64>() / k as f64;
                eval += (shares.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / k as f64).sqrt();
            }
            eval /= 2.0;
            let samples = per_fold[fold][0] + per_fold[fold][1];
            per_fold[fold][0] -= groups[g][0];
            per_fold[fold][1] -= groups[g][1];
            let better = match best {
                None => true,
                Some((e, s, _)) => eval < e - 1e-12 || ((eval - e).abs() <= 1e-12 && samples < s),
            };
            if better {
                best = Some((eval, samples, fold));
            }
        }
        let fold = best.map_or(0, |b| b.2);
        per_fold[fold][0] += groups[g][0];
        per_fold[fold][1] += groups[g][1];
        assignment[g] = fold;
    }
    assignment
}

/// How an 80 / 20 split of windows (the realism discriminators') divides the real ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitBy {
    /// Windows at random (the paper).
    Windows,
    /// Real windows by session.
    Sessions,
}

/// `idx` (windows with a group id each in `groups`) divided 80 / 20 by whole groups: groups in a
/// seeded order go to the test side until it holds a fifth of the windows. Both sides keep
/// `idx`'s order.
pub fn divide_by_groups(idx: &[usize], groups: &[usize], rng: &mut SplitMix64) -> (Vec<usize>, Vec<usize>) {
    let mut ids: Vec<usize> = idx.iter().map(|&i| groups[i]).collect();
    ids.sort_unstable();
    ids.dedup();
    rng.shuffle(&mut ids);
    let mut test_groups = std::collections::HashSet::new();
    let mut in_test = 0usize;
    for g in ids {
        if in_test * 5 >= idx.len() {
            break;
        }
        in_test += idx.iter().filter(|&&i| groups[i] == g).count();
        test_groups.insert(g);
    }
    idx.iter().partition(|&&i| !test_groups.contains(&groups[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_group_once_and_balanced() {
        // 20 sessions: half all-negative (100 frames), half with 40 positives of 100.
        let groups: Vec<ClassCounts> = (0..20).map(|i| if i % 2 == 0 { [100, 0] } else { [60, 40] }).collect();
        let a = stratified_group_k_fold(&groups, 5, 3);
        assert_eq!(a.len(), 20);
        for fold in 0..5 {
            let members: Vec<usize> = (0..20).filter(|&g| a[g] == fold).collect();
            assert_eq!(members.len(), 4, "fold {fold}");
            let pos: usize = members.iter().map(|&g| groups[g][1]).sum();
            assert_eq!(pos, 80, "fold {fold} gets two positive sessions");
        }
        // Same seed, same folds; another seed, another assignment of the same shape.
        assert_eq!(a, stratified_group_k_fold(&groups, 5, 3));
        assert_ne!(a, stratified_group_k_fold(&groups, 5, 4));
    }
}
