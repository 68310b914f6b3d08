//! Deterministic model-selection splits of the cross-validation: seeded shuffle splits and
//! k-fold.

use rand::seq::SliceRandom;
use rand::SeedableRng;

/// `trials` random train/test splits of `0..n` with `test_fraction` of the points in the test
/// set (rounded, at least one on each side), each trial seeded from `(seed, trial)`.
pub fn shuffle_split(
    n: usize,
    test_fraction: f64,
    trials: usize,
    seed: u64,
) -> Vec<(Vec<usize>, Vec<usize>)> {
    let n_test = ((n as f64 * test_fraction).round() as usize).clamp(1.min(n), n.saturating_sub(1));
    (0..trials)
        .map(|t| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                seed ^ (t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let mut idx: Vec<usize> = (0..n).collect();
            idx.shuffle(&mut rng);
            let test = idx[..n_test].to_vec();
            let train = idx[n_test..].to_vec();
            (train, test)
        })
        .collect()
}

/// `k` folds of a seeded permutation of `0..n`: fold `i` is the test set of split `i`.
pub fn kfold(n: usize, k: usize, seed: u64) -> Vec<(Vec<usize>, Vec<usize>)> {
    let k = k.clamp(1, n.max(1));
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    (0..k)
        .map(|f| {
            let lo = f * n / k;
            let hi = (f + 1) * n / k;
            let test = idx[lo..hi].to_vec();
            let train = idx[..lo].iter().chain(&idx[hi..]).copied().collect();
            (train, test)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_partition_the_data() {
        for (train, test) in shuffle_split(238, 0.2, 4, 7) {
            assert_eq!(test.len(), 48);
            let mut all: Vec<usize> = train.iter().chain(&test).copied().collect();
            all.sort();
            assert_eq!(all, (0..238).collect::<Vec<_>>());
        }
        assert_eq!(shuffle_split(50, 0.2, 3, 1), shuffle_split(50, 0.2, 3, 1));
        assert_ne!(shuffle_split(50, 0.2, 1, 1), shuffle_split(50, 0.2, 1, 2));
        let folds = kfold(23, 5, 3);
        let mut seen: Vec<usize> = folds.iter().flat_map(|(_, t)| t.clone()).collect();
        seen.sort();
        assert_eq!(seen, (0..23).collect::<Vec<_>>());
    }
}
