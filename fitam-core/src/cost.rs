//! Cost classes, and decoding an ensemble's class distribution into a Kalman measurement.

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::config::{CostClassConfig, MAX_CLASSES};

/// How far a distribution's probabilities may sum away from 1 before it is rejected.
pub const PROBABILITY_SUM_TOLERANCE: f32 = 1e-3;

/// Logit the authors' GT-FF policy gives the true class (all others get 0).
pub const GT_FF_LOGIT: f32 = 2.5;

/// How the measurement variance R is derived from the averaged distribution p̄.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum VarianceModel {
    /// R = 1 − max p̄ — what the authors' code does (default).
    OneMinusMax,
    /// R = scale · H(p̄), the entropy in nats — what the paper's text describes.
    Entropy {
        /// Proportionality constant.
        scale: f32,
    },
}

/// A far-field measurement of one polar bin: observed cost z and its variance R.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// z, s/m: the cost of the most likely class.
    pub cost: f32,
    /// R ≥ 0.
    pub variance: f32,
    /// Index of the most likely class (0 = slowest).
    pub class: u8,
}

/// Why a class distribution could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DecodeError {
    /// The distribution has a different number of entries than there are classes.
    WrongLength {
        /// G.
        expected: usize,
        /// Entries given.
        found: usize,
    },
    /// Entry `index` is NaN or infinite.
    NotFinite {
        /// Offending entry.
        index: usize,
    },
    /// Entry `index` is negative.
    Negative {
        /// Offending entry.
        index: usize,
        /// Its value.
        value: f32,
    },
    /// The entries sum to `sum`, more than [`PROBABILITY_SUM_TOLERANCE`] away from 1.
    SumNotOne {
        /// The sum.
        sum: f32,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DecodeError::WrongLength { expected, found } => {
                write!(
                    f,
                    "class distribution has {found} entries, expected {expected}"
                )
            }
            DecodeError::NotFinite { index } => {
                write!(f, "class probability {index} is NaN or infinite")
            }
            DecodeError::Negative { index, value } => {
                write!(f, "class probability {index} is negative ({value})")
            }
            DecodeError::SumNotOne { sum } => write!(f, "class probabilities sum to {sum}, not 1"),
        }
    }
}

impl core::error::Error for DecodeError {}

impl CostClassConfig {
    /// Cost (s/m) written for class `c`: 1 / its representative speed.
    pub fn class_cost(&self, c: usize) -> Option<f32> {
        self.speeds.get(c).map(|v| 1.0 / v)
    }

    /// Class of a cell with true cost `cost` (s/m; +inf impassable), as the authors'
    /// `reduce_speed_to_class`: speed 1/cost, clipped into the edges (so impassable cells are
    /// class 0 and anything faster than the top edge is the fastest class), then the class whose
    /// `[edges[c], edges[c+1])` holds it. None for NaN or negative costs.
    pub fn class_of_cost(&self, cost: f32) -> Option<u8> {
        if cost.is_nan() || cost < 0.0 {
            return None;
        }
        let speed = if cost == f32::INFINITY {
            0.0
        } else if cost == 0.0 {
            f32::INFINITY
        } else {
            1.0 / cost
        };
        let edges = &self.speed_edges;
        let g = edges.len() - 1;
        let v = speed.clamp(edges[0], edges[g]);
        // Largest c with edges[c] ≤ v, at most G − 1.
        let mut c = 0;
        while c + 1 < g && edges[c + 1] <= v {
            c += 1;
        }
        Some(c as u8)
    }

    /// Decodes an averaged class distribution into (z, R). z is the cost of the most likely
    /// class (ties go to the slower class, the cautious choice); R follows `model`.
    pub fn decode(&self, p: &[f32], model: VarianceModel) -> Result<Measurement, DecodeError> {
        let g = self.class_count();
        if p.len() != g {
            return Err(DecodeError::WrongLength {
                expected: g,
                found: p.len(),
            });
        }
        let mut sum = 0.0;
        let mut best = 0;
        for (i, &v) in p.iter().enumerate() {
            if !v.is_finite() {
                return Err(DecodeError::NotFinite { index: i });
            }
            if v < 0.0 {
                return Err(DecodeError::Negative { index: i, value: v });
            }
            sum += v;
            if v > p[best] {
                best = i;
            }
        }
        if (sum - 1.0).abs() > PROBABILITY_SUM_TOLERANCE {
            return Err(DecodeError::SumNotOne { sum });
        }
        let variance = match model {
            VarianceModel::OneMinusMax => (1.0 - p[best]).max(0.0),
            VarianceModel::Entropy { scale } => scale * entropy(p),
        };
        Ok(Measurement {
            cost: 1.0 / self.speeds[best],
            variance,
            class: best as u8,
        })
    }

    /// The distribution the authors' GT-FF policy feeds the decoder for a known label: softmax
    /// of logit [`GT_FF_LOGIT`] on `label` and 0 elsewhere, p = e^2.5 / (e^2.5 + G − 1).
    pub fn gt_distribution(&self, label: u8) -> heapless::Vec<f32, MAX_CLASSES> {
        let g = self.class_count();
        let e = libm::expf(GT_FF_LOGIT);
        let z = e + (g as f32 - 1.0);
        (0..g)
            .map(|c| if c == label as usize { e / z } else { 1.0 / z })
            .collect()
    }
}

/// Shannon entropy in nats, clipped at 0.
pub fn entropy(p: &[f32]) -> f32 {
    let h: f32 = p
        .iter()
        .filter(|&&v| v > 0.0)
        .map(|&v| -v * libm::logf(v))
        .sum();
    h.max(0.0)
}

/// Cost bytes in the Nav2 costmap convention.
pub mod nav2 {
    /// Free space at the robot's top speed.
    pub const FREE: u8 = 0;
    /// Slowest traversable cost.
    pub const MAX_TRAVERSABLE: u8 = 252;
    /// Lethal obstacle (impassable).
    pub const LETHAL: u8 = 254;
    /// No information.
    pub const UNKNOWN: u8 = 255;
}

/// The one mapping from cost (s/m) to a Nav2 cost byte.
///
/// Costs in `[min_cost, max_cost]` map logarithmically onto `0..=252` (costs span two decades,
/// 0.2 to 10 s/m by default, and a log scale keeps road, field and grass apart); cheaper costs
/// clamp to 0, dearer finite costs to 252, +inf is 254 (lethal) and NaN or `None` 255 (unknown).
/// `min_cost` is 1 / robot max speed; `max_cost` the slowest cost a consumer should tell apart.
pub fn cost_to_nav2_byte(cost: Option<f32>, min_cost: f32, max_cost: f32) -> u8 {
    Nav2Scale::new(min_cost, max_cost).byte(cost)
}

/// [`cost_to_nav2_byte`] for one `[min_cost, max_cost]`, its constant logarithm computed once:
/// a whole map's bytes, the same to the bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nav2Scale {
    min_cost: f32,
    max_cost: f32,
    log_range: f32,
}

impl Nav2Scale {
    /// The scale of [`cost_to_nav2_byte`] with these ends.
    pub fn new(min_cost: f32, max_cost: f32) -> Self {
        Self {
            min_cost,
            max_cost,
            log_range: libm::logf(max_cost / min_cost),
        }
    }

    /// The byte of `cost` (see [`cost_to_nav2_byte`]).
    #[inline]
    pub fn byte(&self, cost: Option<f32>) -> u8 {
        let Some(c) = cost else { return nav2::UNKNOWN };
        if c.is_nan() {
            return nav2::UNKNOWN;
        }
        if c == f32::INFINITY {
            return nav2::LETHAL;
        }
        if c <= self.min_cost {
            return nav2::FREE;
        }
        if c >= self.max_cost {
            return nav2::MAX_TRAVERSABLE;
        }
        let t = libm::logf(c / self.min_cost) / self.log_range;
        libm::roundf(t * nav2::MAX_TRAVERSABLE as f32) as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn classes() -> CostClassConfig {
        CostClassConfig::default()
    }

    #[test]
    fn gt_ff_confidence_golden_values() {
        // Reference §5.7: R = 0.141 for G = 3 (p = e^2.5/(e^2.5 + 2) = 0.859).
        let c = classes();
        let p = c.gt_distribution(2);
        let m = c.decode(&p, VarianceModel::OneMinusMax).unwrap();
        assert!((p[2] - 0.858_97).abs() < 1e-4, "{}", p[2]);
        assert!((m.variance - 0.141).abs() < 5e-4, "{}", m.variance);
        assert_eq!(m.class, 2);
        assert!((m.cost - 1.0 / 4.25).abs() < 1e-6);
        // G = 2: R = 0.076; G = 6: R = 0.291.
        for (g, r) in [(2usize, 0.076f32), (6, 0.291)] {
            let e = libm::expf(2.5);
            let p = e / (e + g as f32 - 1.0);
            assert!(((1.0 - p) - r).abs() < 5e-4, "G={g}: {}", 1.0 - p);
        }
    }

    #[test]
    fn entropy_model_is_proportional_to_entropy() {
        let c = classes();
        let p = [1.0 / 3.0; 3];
        let m = c.decode(&p, VarianceModel::Entropy { scale: 2.0 }).unwrap();
        assert!((m.variance - 2.0 * libm::logf(3.0)).abs() < 1e-5);
        // Ties go to the slowest class.
        assert_eq!(m.class, 0);
        let m = c
            .decode(&[0.0, 1.0, 0.0], VarianceModel::Entropy { scale: 1.0 })
            .unwrap();
        assert_eq!(m.variance, 0.0);
        assert_eq!(m.class, 1);
    }

    #[test]
    fn bad_distributions_are_rejected() {
        let c = classes();
        let m = VarianceModel::OneMinusMax;
        assert_eq!(
            c.decode(&[0.5, 0.5], m),
            Err(DecodeError::WrongLength {
                expected: 3,
                found: 2
            })
        );
        assert_eq!(
            c.decode(&[f32::NAN, 0.5, 0.5], m),
            Err(DecodeError::NotFinite { index: 0 })
        );
        assert_eq!(
            c.decode(&[-0.1, 0.6, 0.5], m),
            Err(DecodeError::Negative {
                index: 0,
                value: -0.1
            })
        );
        assert!(matches!(
            c.decode(&[0.2, 0.2, 0.2], m),
            Err(DecodeError::SumNotOne { .. })
        ));
        assert!(c.decode(&[0.2, 0.3, 0.5005], m).is_ok());
    }

    #[test]
    fn class_of_cost_follows_the_speed_edges() {
        let c = classes();
        // Land-cover costs of the reference: road 0.2, field 0.333, grass 0.5, young forest 1,
        // forest 2, marsh 4, beach 10, impassable inf.
        let cases = [
            (0.2, 2),
            (0.333, 1),
            (0.5, 1),
            (1.0, 0),
            (2.0, 0),
            (4.0, 0),
            (10.0, 0),
            (f32::INFINITY, 0),
            (0.1, 2),
            (0.0, 2),
        ];
        for (cost, class) in cases {
            assert_eq!(c.class_of_cost(cost), Some(class), "cost {cost}");
        }
        assert_eq!(c.class_of_cost(f32::NAN), None);
        assert_eq!(c.class_of_cost(-1.0), None);
    }

    #[test]
    fn nav2_bytes() {
        let (lo, hi) = (0.2, 10.0);
        assert_eq!(cost_to_nav2_byte(Some(0.2), lo, hi), 0);
        assert_eq!(cost_to_nav2_byte(Some(0.1), lo, hi), 0);
        assert_eq!(cost_to_nav2_byte(Some(10.0), lo, hi), 252);
        assert_eq!(cost_to_nav2_byte(Some(50.0), lo, hi), 252);
        assert_eq!(cost_to_nav2_byte(Some(f32::INFINITY), lo, hi), 254);
        assert_eq!(cost_to_nav2_byte(None, lo, hi), 255);
        assert_eq!(cost_to_nav2_byte(Some(f32::NAN), lo, hi), 255);
        let mid = cost_to_nav2_byte(Some(libm::sqrtf(2.0)), lo, hi);
        assert_eq!(mid, 126);
        let mut last = 0;
        for i in 0..100 {
            let b = cost_to_nav2_byte(Some(0.2 + i as f32 * 0.1), lo, hi);
            assert!(b >= last);
            last = b;
        }
    }
}
