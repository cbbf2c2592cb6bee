//! Baselines FITAM is compared with, trained from the same drive logs.

pub mod hadsell;
