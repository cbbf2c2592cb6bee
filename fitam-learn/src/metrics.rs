//! Scores of a trained model on held-out data: the paper's Table IV metric.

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
}
