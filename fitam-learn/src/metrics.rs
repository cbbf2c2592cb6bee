//! Scores of a trained model on held-out data: the paper's Table IV metric, confusion counts and
//! a bootstrap interval of the metric over frames.

/// Class-weighted one-vs-rest ROC AUC (scikit-learn's `average="weighted"`): the AUC of each
/// class present with both positives and negatives, weighted by its support. `probs` holds
/// `labels.len() · classes` values. None when fewer than two classes occur.
pub fn weighted_auc(probs: &[f32], labels: &[u8], classes: usize) -> Option<f64> {
    let n = labels.len();
    let mut total = 0.0;
    let mut weight = 0usize;
    for c in 0..classes {
        let pos = labels.iter().filter(|&&l| l as usize == c).count();
        if pos == 0 || pos == n {
            continue;
        }
        let scores: Vec<(f32, bool)> = (0..n)
            .map(|i| (probs[i * classes + c], labels[i] as usize == c))
            .collect();
        total += auc(scores) * pos as f64;
        weight += pos;
    }
    (weight > 0 && labels.iter().any(|&l| labels[0] != l)).then(|| total / weight as f64)
}

/// Confusion counts `[true class][predicted class]`, the prediction being the argmax of each
/// sample's `classes` probabilities (the first of equal maxima).
pub fn confusion(probs: &[f32], labels: &[u8], classes: usize) -> Vec<Vec<usize>> {
    let mut m = vec![vec![0usize; classes]; classes];
    for (d, &l) in probs.chunks_exact(classes).zip(labels) {
        let pred = (0..classes).fold(0, |best, c| if d[c] > d[best] { c } else { best });
        if let Some(row) = m.get_mut(l as usize) {
            row[pred] += 1;
        }
    }
    m
}

/// Percentile interval of [`weighted_auc`] over `reps` bootstrap resamples of whole groups
/// (e.g. frames: neighbouring slices of one frame are not independent), drawn with
/// replacement by a ChaCha8 generator seeded with `seed`; `level` is the coverage, e.g. 0.95.
/// `groups[i]` is sample i's group id. None when fewer than two groups occur or too few
/// resamples have two classes.
pub fn bootstrap_auc_interval(
    probs: &[f32],
    labels: &[u8],
    groups: &[u32],
    classes: usize,
    reps: usize,
    level: f64,
    seed: u64,
) -> Option<[f64; 2]> {
    use rand::{Rng, SeedableRng};
    let mut ids: Vec<u32> = groups.to_vec();
    ids.sort_unstable();
    ids.dedup();
    if ids.len() < 2 || reps == 0 {
        return None;
    }
    // Samples of each group, by position in `ids`.
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); ids.len()];
    for (i, g) in groups.iter().enumerate() {
        let k = ids.binary_search(g).expect("every group is in ids");
        members[k].push(i);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut aucs = Vec::with_capacity(reps);
    let (mut p, mut l) = (Vec::new(), Vec::new());
    for _ in 0..reps {
        p.clear();
        l.clear();
        for _ in 0..ids.len() {
            for &i in &members[rng.random_range(0..ids.len())] {
                p.extend_from_slice(&probs[i * classes..(i + 1) * classes]);
                l.push(labels[i]);
            }
        }
        if let Some(a) = weighted_auc(&p, &l, classes) {
            aucs.push(a);
        }
    }
    if aucs.len() < reps.div_ceil(2) {
        return None;
    }
    aucs.sort_by(f64::total_cmp);
    let q = |f: f64| aucs[((f * (aucs.len() - 1) as f64).round() as usize).min(aucs.len() - 1)];
    let tail = (1.0 - level.clamp(0.0, 1.0)) / 2.0;
    Some([q(tail), q(1.0 - tail)])
}

/// Mann–Whitney AUC with ties counted as one half.
fn auc(mut scores: Vec<(f32, bool)>) -> f64 {
    scores.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut rank_sum, mut pos, mut i) = (0.0f64, 0usize, 0usize);
    while i < scores.len() {
        let mut j = i;
        while j < scores.len() && scores[j].0 == scores[i].0 {
            j += 1;
        }
        let mid_rank = (i + j + 1) as f64 / 2.0; // ranks i+1 ..= j
        for s in &scores[i..j] {
            if s.1 {
                rank_sum += mid_rank;
                pos += 1;
            }
        }
        i = j;
    }
    let neg = scores.len() - pos;
    (rank_sum - (pos * (pos + 1)) as f64 / 2.0) / (pos as f64 * neg as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_matches_hand_computed_values() {
        // Perfect separation, perfect inversion, and a tie.
        assert_eq!(auc(vec![(0.1, false), (0.9, true)]), 1.0);
        assert_eq!(auc(vec![(0.9, false), (0.1, true)]), 0.0);
        assert_eq!(auc(vec![(0.5, false), (0.5, true)]), 0.5);
        // 2 positives, 2 negatives, one misordered pair of four: 0.75.
        let s = vec![(0.1, false), (0.4, true), (0.5, false), (0.8, true)];
        assert!((auc(s) - 0.75).abs() < 1e-12);
    }

    #[test]
    fn weighted_auc_weights_by_support() {
        // Class 0 perfectly ranked; class 1 inverted; two classes, supports 3 and 1.
        let labels = [0u8, 0, 0, 1];
        let probs = [0.9, 0.1, 0.8, 0.2, 0.7, 0.3, 0.95, 0.05];
        // Class 0: positives 0.9, 0.8, 0.7 vs negative 0.95 → AUC 0; class 1: positive 0.05
        // vs 0.1, 0.2, 0.3 → 0. Weighted 0.
        assert_eq!(weighted_auc(&probs, &labels, 2), Some(0.0));
        let probs = [0.9, 0.1, 0.8, 0.2, 0.7, 0.3, 0.1, 0.9];
        assert_eq!(weighted_auc(&probs, &labels, 2), Some(1.0));
        assert_eq!(weighted_auc(&[0.5, 0.5], &[1], 2), None);
    }

    #[test]
    fn confusion_counts_argmax_per_true_class() {
        let probs = [0.9, 0.1, 0.2, 0.8, 0.6, 0.4, 0.3, 0.7];
        let labels = [0u8, 0, 1, 1];
        assert_eq!(confusion(&probs, &labels, 2), vec![vec![1, 1], vec![1, 1]]);
    }

    #[test]
    fn bootstrap_interval_brackets_the_auc_and_narrows_with_data() {
        use rand::{Rng, SeedableRng};
        // Noisy scores: class 1 scores higher on average. Groups of 4 samples.
        let sample = |n: usize, seed: u64| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut probs = Vec::new();
            let mut labels = Vec::new();
            for i in 0..n {
                let l = (i % 2) as u8;
                let p1: f32 = (0.35 + 0.3 * l as f32 + rng.random_range(-0.3..0.3)).clamp(0.0, 1.0);
                probs.extend_from_slice(&[1.0 - p1, p1]);
                labels.push(l);
            }
            let groups: Vec<u32> = (0..n as u32).map(|i| i / 4).collect();
            (probs, labels, groups)
        };
        let (p, l, g) = sample(400, 1);
        let auc = weighted_auc(&p, &l, 2).unwrap();
        let [lo, hi] = bootstrap_auc_interval(&p, &l, &g, 2, 200, 0.95, 7).unwrap();
        assert!(
            lo < auc && auc < hi && lo > 0.5 && hi <= 1.0,
            "{lo} {auc} {hi}"
        );
        // Seeded: the same interval again.
        assert_eq!(
            bootstrap_auc_interval(&p, &l, &g, 2, 200, 0.95, 7),
            Some([lo, hi])
        );
        let (p, l, g) = sample(40, 1);
        let [lo_small, hi_small] = bootstrap_auc_interval(&p, &l, &g, 2, 200, 0.95, 7).unwrap();
        assert!(hi_small - lo_small > hi - lo);
        // One group only: no interval.
        assert_eq!(
            bootstrap_auc_interval(&p, &l, &[0; 40], 2, 50, 0.95, 7),
            None
        );
    }
}
