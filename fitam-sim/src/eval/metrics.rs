//! Paired metrics against No FF (the reference repository has no metrics script; these are
//! the paper's Table I quantities, defined in the README).
//!
//! Trials pair by (world, query). For a method M and the baseline B:
//! - **% trials improved**: among pairs where both reached the goal, the share with
//!   cost(M) < cost(B), with a 95 % Wilson score interval (a proportion's interval that stays
//!   inside [0, 100] and does not collapse to ± 0 at 0 % or 100 %);
//! - **average % difference**: among the same pairs, the mean of 100·(cost(B) − cost(M))/cost(B)
//!   — positive means M is cheaper, as in the paper — ± 1.96 standard errors;
//! - **mean cost**: M's and B's mean cost over the same pairs, so that rows compare on the same
//!   queries (a mean over each method's own successes would favour the method that fails on
//!   the hard ones);
//! - **% failed**: the share of M's trials that did not reach the goal for a navigation reason
//!   (iteration limit, no path), with its Wilson interval. A trial ended by a far-field
//!   predictor error is a fault of the software, not of navigation: it is counted apart
//!   (`predictor_errors`) and left out of the failure rate and of the pairs.

use serde::{Deserialize, Serialize};

use super::{TrialFailure, TrialRecord};

/// A mean with its 95 % confidence half-width.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Mean.
    pub mean: f64,
    /// 1.96 × standard error.
    pub ci95: f64,
}

impl Estimate {
    /// Mean and 95 % half-width of `xs` (sample standard deviation); NaN for no samples.
    pub fn of(xs: &[f64]) -> Self {
        let n = xs.len() as f64;
        if xs.is_empty() {
            return Self {
                mean: f64::NAN,
                ci95: f64::NAN,
            };
        }
        let mean = xs.iter().sum::<f64>() / n;
        let var = if xs.len() > 1 {
            xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        Self {
            mean,
            ci95: 1.96 * (var / n).sqrt(),
        }
    }
}

/// A percentage of `n` trials with its 95 % Wilson score interval, in percent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Proportion {
    /// Successes (trials improved, or failed).
    pub k: usize,
    /// Trials.
    pub n: usize,
    /// 100 · k / n (NaN for n = 0).
    pub pct: f64,
    /// Lower end of the 95 % Wilson interval, percent.
    pub lo: f64,
    /// Upper end, percent.
    pub hi: f64,
}

impl Proportion {
    /// `k` of `n`, with the Wilson score interval at z = 1.96.
    pub fn wilson(k: usize, n: usize) -> Self {
        if n == 0 {
            return Self {
                k,
                n,
                pct: f64::NAN,
                lo: f64::NAN,
                hi: f64::NAN,
            };
        }
        const Z: f64 = 1.96;
        let (kf, nf) = (k as f64, n as f64);
        let p = kf / nf;
        let z2 = Z * Z;
        let centre = (p + z2 / (2.0 * nf)) / (1.0 + z2 / nf);
        let half = Z / (1.0 + z2 / nf) * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt();
        Self {
            k,
            n,
            pct: 100.0 * p,
            lo: 100.0 * (centre - half).max(0.0),
            hi: 100.0 * (centre + half).min(1.0),
        }
    }
}

/// One method's row of the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// Method name.
    pub method: String,
    /// Trials of this method.
    pub trials: usize,
    /// Pairs where both it and the baseline reached the goal.
    pub paired: usize,
    /// % of paired trials with lower cost than the baseline.
    pub improved_pct: Proportion,
    /// Mean % cost reduction against the baseline (positive = cheaper).
    pub avg_diff_pct: Estimate,
    /// % of its trials (predictor errors left out) that failed to navigate.
    pub failed_pct: Proportion,
    /// Trials ended by a far-field predictor error.
    pub predictor_errors: usize,
    /// Its mean cost over the paired trials, seconds (for the baseline: over its successes).
    pub mean_cost_s: f64,
    /// The baseline's mean cost over the same pairs, seconds.
    pub baseline_mean_cost_s: f64,
}

fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        f64::NAN
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// Summarises every method in `records` against `baseline`.
pub fn summarize(records: &[TrialRecord], baseline: &str) -> Vec<MethodSummary> {
    let mut methods: Vec<String> = Vec::new();
    for r in records {
        if !methods.contains(&r.policy) {
            methods.push(r.policy.clone());
        }
    }
    let predictor_error = |r: &TrialRecord| matches!(r.failure, Some(TrialFailure::Predictor(_)));
    let base: std::collections::HashMap<(usize, usize), &TrialRecord> = records
        .iter()
        .filter(|r| r.policy == baseline)
        .map(|r| ((r.world, r.query), r))
        .collect();
    methods
        .iter()
        .map(|m| {
            let mine: Vec<&TrialRecord> = records.iter().filter(|r| &r.policy == m).collect();
            let errors = mine.iter().filter(|r| predictor_error(r)).count();
            let navigated = mine.len() - errors;
            let failed = mine
                .iter()
                .filter(|r| !r.reached_goal && !predictor_error(r))
                .count();
            let (mut improved, mut diff, mut cost, mut base_cost) =
                (0, Vec::new(), Vec::new(), Vec::new());
            for r in &mine {
                if let Some(b) = base.get(&(r.world, r.query))
                    && r.reached_goal
                    && b.reached_goal
                    && b.cost_s > 0.0
                {
                    improved += usize::from(r.cost_s < b.cost_s);
                    diff.push(100.0 * (b.cost_s - r.cost_s) / b.cost_s);
                    cost.push(r.cost_s);
                    base_cost.push(b.cost_s);
                }
            }
            let own: Vec<f64> = mine
                .iter()
                .filter(|r| r.reached_goal)
                .map(|r| r.cost_s)
                .collect();
            let is_baseline = m == baseline;
            MethodSummary {
                method: m.clone(),
                trials: mine.len(),
                paired: diff.len(),
                improved_pct: Proportion::wilson(improved, diff.len()),
                avg_diff_pct: Estimate::of(&diff),
                failed_pct: Proportion::wilson(failed, navigated),
                predictor_errors: errors,
                mean_cost_s: if is_baseline { mean(&own) } else { mean(&cost) },
                baseline_mean_cost_s: if is_baseline {
                    mean(&own)
                } else {
                    mean(&base_cost)
                },
            }
        })
        .collect()
}

/// The Table-I-style Markdown table: percentages of trials with their 95 % Wilson interval,
/// the average difference ± 1.96 SE, and the paired mean costs.
pub fn markdown_table(summaries: &[MethodSummary], baseline: &str) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "| Method | Trials | Pairs | % Trials Imp ↑ | Avg. % Diff ↑ | % Failed ↓ | Predictor errors | Mean cost (s): method / {baseline}, paired |\n"
    ));
    s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|\n");
    let est = |e: &Estimate| {
        if e.mean.is_nan() {
            "–".to_string()
        } else {
            format!("{:.1} ± {:.1}", e.mean, e.ci95)
        }
    };
    let prop = |p: &Proportion| {
        if p.pct.is_nan() {
            "–".to_string()
        } else {
            format!("{:.1} [{:.1}, {:.1}]", p.pct, p.lo, p.hi)
        }
    };
    for m in summaries {
        let (pairs, imp, diff, cost) = if m.method == baseline {
            (
                "–".to_string(),
                "(baseline)".to_string(),
                "(baseline)".to_string(),
                format!("{:.1} (its successes)", m.mean_cost_s),
            )
        } else {
            (
                m.paired.to_string(),
                prop(&m.improved_pct),
                est(&m.avg_diff_pct),
                format!("{:.1} / {:.1}", m.mean_cost_s, m.baseline_mean_cost_s),
            )
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
            m.method,
            m.trials,
            pairs,
            imp,
            diff,
            prop(&m.failed_pct),
            m.predictor_errors,
            cost
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(policy: &str, query: usize, cost: f64, ok: bool) -> TrialRecord {
        TrialRecord {
            world: 0,
            query,
            policy: policy.into(),
            start: (0, 0),
            goal: (1, 1),
            straight_line_m: 1.0,
            optimal_cost_s: 1.0,
            reached_goal: ok,
            cost_s: cost,
            distance_m: 1.0,
            iterations: 1,
            failure: None,
        }
    }

    #[test]
    fn paired_metrics() {
        let mut records = vec![
            rec("No FF", 0, 100.0, true),
            rec("No FF", 1, 100.0, true),
            rec("No FF", 2, 100.0, false),
            rec("No FF", 3, 200.0, true),
            rec("X", 0, 80.0, true),
            rec("X", 1, 110.0, true),
            rec("X", 2, 50.0, true),
            rec("X", 3, 0.0, false),
        ];
        records[7].failure = Some(TrialFailure::Predictor("NaN".into()));
        let s = summarize(&records, "No FF");
        let x = s.iter().find(|m| m.method == "X").unwrap();
        assert_eq!(x.paired, 2);
        assert_eq!((x.improved_pct.k, x.improved_pct.n), (1, 2));
        assert_eq!(x.improved_pct.pct, 50.0);
        assert!((x.avg_diff_pct.mean - 5.0).abs() < 1e-9); // (20 − 10) / 2
        // The predictor error is counted apart, not as a navigation failure.
        assert_eq!(x.predictor_errors, 1);
        assert_eq!((x.failed_pct.k, x.failed_pct.n), (0, 3));
        // Mean costs over the two pairs both finished: (80 + 110) / 2 against 100.
        assert!((x.mean_cost_s - 95.0).abs() < 1e-9);
        assert!((x.baseline_mean_cost_s - 100.0).abs() < 1e-9);
        let b = s.iter().find(|m| m.method == "No FF").unwrap();
        assert!((b.failed_pct.pct - 25.0).abs() < 1e-9);
        assert!((b.mean_cost_s - 400.0 / 3.0).abs() < 1e-9);
        // 95 % half-width of {20, −10}: sd = 21.21, se = 15, × 1.96.
        assert!((x.avg_diff_pct.ci95 - 1.96 * 15.0).abs() < 1e-6);
        let t = markdown_table(&s, "No FF");
        assert!(
            t.contains(
                "| X | 4 | 2 | 50.0 [9.5, 90.5] | 5.0 ± 29.4 | 0.0 [0.0, 56.2] | 1 | 95.0 / 100.0 |"
            ),
            "{t}"
        );
    }

    #[test]
    fn wilson_interval_matches_published_values_and_never_collapses() {
        // Newcombe (1998), Table I: 81/263 → 0.2553–0.3662; 0/10 → 0–0.2775;
        // 10/10 → 0.7225–1 (z = 1.96).
        let p = Proportion::wilson(81, 263);
        assert!(
            (p.lo - 25.53).abs() < 0.01 && (p.hi - 36.62).abs() < 0.01,
            "{p:?}"
        );
        let zero = Proportion::wilson(0, 10);
        assert_eq!(zero.lo, 0.0);
        assert!((zero.hi - 27.75).abs() < 0.01, "{zero:?}");
        let all = Proportion::wilson(10, 10);
        assert!((all.lo - 72.25).abs() < 0.01 && all.hi == 100.0, "{all:?}");
        assert!(Proportion::wilson(0, 0).pct.is_nan());
    }
}
