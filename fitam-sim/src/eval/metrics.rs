//! Paired metrics against No FF (the reference repository has no metrics script; these are
//! the paper's Table I quantities, defined in the README).
//!
//! Trials pair by (world, query). For a method M and the baseline B:
//! - **% trials improved**: among pairs where both reached the goal, the share with
//!   cost(M) < cost(B);
//! - **average % difference**: among the same pairs, the mean of 100·(cost(B) − cost(M))/cost(B)
//!   — positive means M is cheaper, as in the paper;
//! - **% failed**: the share of M's trials that did not reach the goal.
//!
//! Each comes with a 95 % confidence half-width, 1.96 × the standard error of the mean.

use serde::{Deserialize, Serialize};

use super::TrialRecord;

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
    pub improved_pct: Estimate,
    /// Mean % cost reduction against the baseline (positive = cheaper).
    pub avg_diff_pct: Estimate,
    /// % of its trials that failed.
    pub failed_pct: Estimate,
    /// Mean trial cost over its successful trials, seconds.
    pub mean_cost_s: f64,
}

/// Summarises every method in `records` against `baseline`.
pub fn summarize(records: &[TrialRecord], baseline: &str) -> Vec<MethodSummary> {
    let mut methods: Vec<String> = Vec::new();
    for r in records {
        if !methods.contains(&r.policy) {
            methods.push(r.policy.clone());
        }
    }
    let base: std::collections::HashMap<(usize, usize), &TrialRecord> = records
        .iter()
        .filter(|r| r.policy == baseline)
        .map(|r| ((r.world, r.query), r))
        .collect();
    methods
        .iter()
        .map(|m| {
            let mine: Vec<&TrialRecord> = records.iter().filter(|r| &r.policy == m).collect();
            let failed: Vec<f64> = mine
                .iter()
                .map(|r| if r.reached_goal { 0.0 } else { 100.0 })
                .collect();
            let (mut improved, mut diff) = (Vec::new(), Vec::new());
            for r in &mine {
                if let Some(b) = base.get(&(r.world, r.query))
                    && r.reached_goal
                    && b.reached_goal
                    && b.cost_s > 0.0
                {
                    improved.push(if r.cost_s < b.cost_s { 100.0 } else { 0.0 });
                    diff.push(100.0 * (b.cost_s - r.cost_s) / b.cost_s);
                }
            }
            let ok: Vec<f64> = mine
                .iter()
                .filter(|r| r.reached_goal)
                .map(|r| r.cost_s)
                .collect();
            MethodSummary {
                method: m.clone(),
                trials: mine.len(),
                paired: diff.len(),
                improved_pct: Estimate::of(&improved),
                avg_diff_pct: Estimate::of(&diff),
                failed_pct: Estimate::of(&failed),
                mean_cost_s: if ok.is_empty() {
                    f64::NAN
                } else {
                    ok.iter().sum::<f64>() / ok.len() as f64
                },
            }
        })
        .collect()
}

/// The Table-I-style Markdown table.
pub fn markdown_table(summaries: &[MethodSummary], baseline: &str) -> String {
    let mut s = String::new();
    s.push_str(
        "| Method | Trials | % Trials Imp ↑ | Avg. % Diff ↑ | % Failed ↓ | Mean cost (s) |\n",
    );
    s.push_str("|---|---:|---:|---:|---:|---:|\n");
    let fmt = |e: &Estimate| {
        if e.mean.is_nan() {
            "–".to_string()
        } else {
            format!("{:.1} ± {:.1}", e.mean, e.ci95)
        }
    };
    for m in summaries {
        let (imp, diff) = if m.method == baseline {
            ("(baseline)".to_string(), "(baseline)".to_string())
        } else {
            (fmt(&m.improved_pct), fmt(&m.avg_diff_pct))
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} | {:.1} |\n",
            m.method, m.trials, imp, diff, m.failed_pct.mean, m.mean_cost_s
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
        let records = vec![
            rec("No FF", 0, 100.0, true),
            rec("No FF", 1, 100.0, true),
            rec("No FF", 2, 100.0, false),
            rec("X", 0, 80.0, true),
            rec("X", 1, 110.0, true),
            rec("X", 2, 50.0, true),
        ];
        let s = summarize(&records, "No FF");
        let x = s.iter().find(|m| m.method == "X").unwrap();
        assert_eq!(x.paired, 2);
        assert_eq!(x.improved_pct.mean, 50.0);
        assert!((x.avg_diff_pct.mean - 5.0).abs() < 1e-9); // (20 − 10) / 2
        assert_eq!(x.failed_pct.mean, 0.0);
        let b = s.iter().find(|m| m.method == "No FF").unwrap();
        assert!((b.failed_pct.mean - 100.0 / 3.0).abs() < 1e-9);
        // 95 % half-width of {20, −10}: sd = 21.21, se = 15, × 1.96.
        assert!((x.avg_diff_pct.ci95 - 1.96 * 15.0).abs() < 1e-6);
        let t = markdown_table(&s, "No FF");
        assert!(
            t.contains("| X | 3 | 50.0 ± 98.0 | 5.0 ± 29.4 | 0.0 |"),
            "{t}"
        );
    }
}
