//! Training the patch classifier with the ensemble's epoch loop.

use std::time::Instant;

use candle_core::{D, Device, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::dataset::Sample;
use crate::train::{
    ClassWeighting, EpochStats, Labelled, TrainConfig, TrainError, ValidationSplit, fit, make_plan,
    select_rows,
};

use super::{DataError, HadsellConfig, HadsellError, PatchDataset, SpatialLabelNet};

use super::ops::forward;

/// What training the patch classifier did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialLabelReport {
    /// Labelled patches before balancing (free, obstacle).
    pub labelled: (usize, usize),
    /// Samples trained on (both classes, after balancing).
    pub samples: usize,
    /// Per epoch.
    pub history: Vec<EpochStats>,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: f64,
    /// Accuracy on the held-out split with the kept weights.
    pub val_accuracy: f64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Trains the patch classifier on `ds` with cross-entropy (the ensemble's epoch loop with one
/// member: a seeded 80/20 split, early stopping, best weights restored).
pub fn train_net(
    ds: &PatchDataset,
    cfg: &HadsellConfig,
    progress: bool,
) -> Result<(SpatialLabelNet, SpatialLabelReport), HadsellError> {
    cfg.validate()?;
    let started = Instant::now();
    if ds.rows != cfg.patch_rows || ds.cols != cfg.patch_cols {
        return Err(DataError::PatchSize {
            rows: ds.rows,
            cols: ds.cols,
            cfg_rows: cfg.patch_rows,
            cfg_cols: cfg.patch_cols,
        }
        .into());
    }
    let counts = ds.labels.iter().fold([0usize; 2], |mut c, &l| {
        c[l as usize] += 1;
        c
    });
    if counts[0] < 2 || counts[1] < 2 {
        return Err(DataError::TooFewPatches {
            free: counts[0],
            obstacle: counts[1],
        }
        .into());
    }
    let samples: Vec<Sample> = ds
        .labels
        .iter()
        .enumerate()
        .map(|(i, &l)| Sample {
            frame: i as u32,
            column: 0,
            bin: 0,
            label: l,
            weight: 1.0,
        })
        .collect();
    let labelled = Labelled {
        samples: &samples,
        bins: 1,
        classes: 2,
    };
    let tc = TrainConfig {
        members: 1,
        layers: Vec::new(),
        // Every training patch trains the one member; validation is blocks of consecutive
        // patches (patches are in frame order, so these are blocks of the drive), as for
        // FITAM's ensemble.
        bootstrap_fraction: 1.0,
        batch_size: cfg.batch_size,
        optimizer: cfg.optimizer.clone(),
        max_epochs: cfg.max_epochs,
        patience: cfg.patience,
        seed: cfg.seed,
        class_weighting: ClassWeighting::Balanced,
        validation: ValidationSplit {
            fraction: cfg.validation_fraction,
            block_frames: 25,
        },
    };
    let plan = make_plan(&labelled, &tc)?;
    let device = Device::Cpu;
    let x = Tensor::from_slice(&ds.data, (ds.len(), ds.rows, ds.cols, 3), &device)?;
    let init = SpatialLabelNet::init(ds.rows, ds.cols, cfg.seed)?;
    let vars: Vec<Var> = init
        .tensors
        .iter()
        .map(Var::from_tensor)
        .collect::<Result<_, _>>()?;
    let (rows, cols) = (ds.rows, ds.cols);
    let logits_of = |tensors: &[Tensor], chunk: &[usize]| -> Result<Tensor, TrainError> {
        let xb = select_rows(&x, chunk)?;
        let logits = forward(tensors, rows, cols, &xb)?;
        Ok(logits.reshape((chunk.len(), 1, 1, 2))?)
    };
    let fitted = fit(&labelled, &tc, &plan, vars, &logits_of, progress)?;
    let net = SpatialLabelNet::from_tensors(rows, cols, fitted.weights)?;
    // Held-out accuracy of the kept weights.
    let val: Vec<usize> = (0..ds.len()).filter(|&i| plan.validation[i]).collect();
    let mut correct = 0usize;
    for chunk in val.chunks(cfg.batch_size) {
        let pred = net
            .logits(&select_rows(&x, chunk)?)?
            .argmax(D::Minus1)?
            .to_vec1::<u32>()?;
        correct += chunk
            .iter()
            .zip(pred)
            .filter(|&(&i, p)| ds.labels[i] as u32 == p)
            .count();
    }
    let report = SpatialLabelReport {
        labelled: ds.labelled,
        samples: ds.len(),
        history: fitted.history,
        best_epoch: fitted.best_epoch,
        best_val_loss: fitted.best_val_loss,
        val_accuracy: correct as f64 / val.len().max(1) as f64,
        seconds: started.elapsed().as_secs_f64(),
    };
    Ok((net, report))
}
