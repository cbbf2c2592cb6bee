//! The baseline's settings and the footline ranges they give.

use serde::{Deserialize, Serialize};

use crate::train::OptimizerConfig;

use super::{FOOTLINE_BIN_MARGIN_M, HadsellError};

/// The baseline's settings (defaults: the reference's, derived for our camera where they
/// depend on it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HadsellConfig {
    /// Nearest footline, metres.
    pub min_range_m: f32,
    /// Farthest footline, metres.
    pub max_range_m: f32,
    /// Number of footlines, log-spaced.
    pub footlines: usize,
    /// Apparent height of each band at its footline's range, metres.
    pub band_height_m: f32,
    /// Patch height, pixels (even, ≥ 10).
    pub patch_rows: usize,
    /// Patch width, pixels (even, ≥ 10).
    pub patch_cols: usize,
    /// Obstacle dilation, metres (city-block).
    pub dilation_m: f32,
    /// Cost written for an obstacle patch, s/m (the reference's `untraversable_cost_s_per_meter`).
    pub obstacle_cost: f32,
    /// Cap on the training samples of each class after balancing.
    pub max_per_class: usize,
    /// Fraction of the samples held out for early stopping.
    pub validation_fraction: f32,
    /// Samples per batch.
    pub batch_size: usize,
    /// Optimiser.
    pub optimizer: OptimizerConfig,
    /// Epoch limit.
    pub max_epochs: usize,
    /// Epochs without validation improvement before stopping.
    pub patience: usize,
    /// Seed of the balancing, initial weights, split and batch order.
    pub seed: u64,
}

impl Default for HadsellConfig {
    /// The reference's geometry and model; AdamW at 2e-3 for ≤ 12 epochs (patience 6) on at
    /// most 3000 patches per class, instead of its SGD at 1e-3 for ≤ 100 epochs, so that it
    /// trains in seconds on 2 CPU cores (as the ensemble's training deviates).
    fn default() -> Self {
        Self {
            min_range_m: 25.0,
            max_range_m: 100.0,
            footlines: 7,
            band_height_m: 1.364,
            patch_rows: 10,
            patch_cols: 20,
            dilation_m: 1.0,
            obstacle_cost: 2.0,
            max_per_class: 3000,
            validation_fraction: 0.2,
            batch_size: 256,
            optimizer: OptimizerConfig::AdamW {
                lr: 2e-3,
                weight_decay: 1e-4,
            },
            max_epochs: 12,
            patience: 6,
            seed: 17,
        }
    }
}

impl HadsellConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), HadsellError> {
        let bad = |field: &'static str, value: f64, expected: &'static str| {
            Err(HadsellError::Config {
                field,
                value,
                expected,
            })
        };
        if !(self.min_range_m.is_finite() && self.min_range_m > FOOTLINE_BIN_MARGIN_M) {
            return bad(
                "min_range_m",
                self.min_range_m.into(),
                "> FOOTLINE_BIN_MARGIN_M (1 m)",
            );
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > self.min_range_m) {
            return bad("max_range_m", self.max_range_m.into(), "> min_range_m");
        }
        if !(2..=16).contains(&self.footlines) {
            return bad("footlines", self.footlines as f64, "in 2..=16");
        }
        if !(self.band_height_m.is_finite() && self.band_height_m > 0.0) {
            return bad("band_height_m", self.band_height_m.into(), "> 0");
        }
        for (field, v) in [
            ("patch_rows", self.patch_rows),
            ("patch_cols", self.patch_cols),
        ] {
            if v < 10 || !v.is_multiple_of(2) || v > 256 {
                return bad(field, v as f64, "even and in 10..=256");
            }
        }
        if !(self.dilation_m.is_finite() && self.dilation_m >= 0.0) {
            return bad("dilation_m", self.dilation_m.into(), "≥ 0");
        }
        if !(self.obstacle_cost.is_finite() && self.obstacle_cost > 0.0) {
            return bad("obstacle_cost", self.obstacle_cost.into(), "finite and > 0");
        }
        if self.max_per_class == 0 {
            return bad("max_per_class", 0.0, "≥ 1");
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 1.0) {
            return bad(
                "validation_fraction",
                self.validation_fraction.into(),
                "in (0, 1)",
            );
        }
        if self.batch_size == 0 {
            return bad("batch_size", 0.0, "≥ 1");
        }
        if self.max_epochs == 0 {
            return bad("max_epochs", 0.0, "≥ 1");
        }
        let lr = match self.optimizer {
            OptimizerConfig::Sgd { lr } | OptimizerConfig::AdamW { lr, .. } => lr,
        };
        if !(lr.is_finite() && lr > 0.0) {
            return bad("optimizer.lr", lr, "> 0");
        }
        Ok(())
    }

    /// The footline ranges, metres: `min · (max / min)^(n / (N − 1))`.
    pub fn footline_ranges(&self) -> Vec<f32> {
        let n = self.footlines;
        let ratio = self.max_range_m / self.min_range_m;
        (0..n)
            .map(|i| self.min_range_m * ratio.powf(i as f32 / (n - 1) as f32))
            .collect()
    }

    /// Range-bin edges of the map update: each footline − 1 m, then the last + 1 m.
    pub fn range_edges(&self) -> Vec<f32> {
        let d = self.footline_ranges();
        let mut e: Vec<f32> = d.iter().map(|r| r - FOOTLINE_BIN_MARGIN_M).collect();
        e.push(d[d.len() - 1] + FOOTLINE_BIN_MARGIN_M);
        e
    }
}
