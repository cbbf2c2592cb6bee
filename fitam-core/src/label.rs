//! The self-supervised label rule for one (slice, bin) over a local costmap
//! (paper §IV-B; reference `reduce_speed_to_class`).
//!
//! Over the swath's cells inside the map: the weight is the observed fraction (impassable
//! cells count as observed); no label when it is below `min_weight`. The label is the fastest
//! class whose cells cover at least ρ_bin of the denominator — all bin cells (default, the
//! reference) or the observed ones. When no class reaches ρ_bin the bin is labelled with the
//! slowest class (reference) or gets no label (paper), as configured.
//!
//! [`label_frame`] applies the rule to every (slice, bin) of a frame: the one loop that
//! ground-truth far field, held-out scoring and dataset building share.

use core::fmt;
use core::ops::Range;

use crate::config::{CostClassConfig, LabelConfig, LabelDenominator, MAX_CLASSES, NoWinnerRule};
use crate::geometry::CellIndex;
use crate::polar::{PolarGeometry, Swath, SwathError};

/// What a local costmap knows about one cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CellObservation {
    /// Never observed.
    Unknown,
    /// Observed with this true cost (s/m; +inf impassable).
    Known(f32),
}

/// A local costmap the label rule can read: a robot's accumulated local observations.
pub trait LocalCostmap {
    /// The observation at `cell`, or None when the cell lies outside the map (such cells do
    /// not count at all).
    fn observation(&self, cell: CellIndex) -> Option<CellObservation>;
}

/// A bin's label and its training weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinLabel {
    /// Cost class, 0 = slowest.
    pub class: u8,
    /// Observed fraction of the bin, in [0, 1].
    pub weight: f32,
}

/// Why a bin could not be labelled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LabelError {
    /// The costmap holds a NaN or negative cost at `cell`.
    InvalidCost {
        /// The cell.
        cell: CellIndex,
        /// The cost found.
        cost: f32,
    },
}

impl fmt::Display for LabelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            LabelError::InvalidCost { cell, cost } => write!(
                f,
                "local costmap has invalid cost {cost} at cell ({}, {}) (must be ≥ 0 or +inf)",
                cell.x, cell.y
            ),
        }
    }
}

impl core::error::Error for LabelError {}

/// Labels one polar bin; `Ok(None)` means no label (weight below the minimum, no in-map cells,
/// or no winning class under [`NoWinnerRule::NoLabel`]).
pub fn label_bin<M: LocalCostmap + ?Sized>(
    swath: &Swath,
    map: &M,
    classes: &CostClassConfig,
    rule: &LabelConfig,
) -> Result<Option<BinLabel>, LabelError> {
    let g = classes.class_count();
    let mut counts = [0u32; MAX_CLASSES];
    let (mut total, mut observed) = (0u32, 0u32);
    for cell in swath.cells() {
        match map.observation(cell) {
            None => {}
            Some(CellObservation::Unknown) => total += 1,
            Some(CellObservation::Known(cost)) => {
                let class = classes
                    .class_of_cost(cost)
                    .ok_or(LabelError::InvalidCost { cell, cost })?;
                counts[class as usize] += 1;
                total += 1;
                observed += 1;
            }
        }
    }
    if total == 0 {
        return Ok(None);
    }
    let weight = observed as f32 / total as f32;
    if weight < rule.min_weight || observed == 0 {
        return Ok(None);
    }
    let denominator = match rule.denominator {
        LabelDenominator::AllCells => total,
        LabelDenominator::ObservedCells => observed,
    } as f32;
    let winner = (0..g)
        .rev()
        .find(|&c| counts[c] as f32 / denominator >= rule.min_class_fraction);
    Ok(match (winner, rule.no_winner) {
        (Some(c), _) => Some(BinLabel {
            class: c as u8,
            weight,
        }),
        (None, NoWinnerRule::SlowestClass) => Some(BinLabel { class: 0, weight }),
        (None, NoWinnerRule::NoLabel) => None,
    })
}

/// One polar bin of a frame with its label, as [`label_frame`] hands it to its visitor.
#[derive(Debug, Clone, Copy)]
pub struct FrameBin<'a> {
    /// Slice (0 = the frame's left edge).
    pub slice: usize,
    /// Range bin.
    pub bin: usize,
    /// The bin's swath, for callers that read more of its cells.
    pub swath: &'a Swath,
    /// The label rule's verdict ([`label_bin`]).
    pub label: Option<BinLabel>,
}

/// Why [`label_frame`] stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameLabelError<E> {
    /// A slice or its swath could not be formed (the yaw is not finite, or a slice ≥ K).
    Swath(SwathError),
    /// The costmap holds an invalid cost (see [`label_bin`]).
    Label(LabelError),
    /// The visitor returned this error.
    Visit(E),
}

impl<E: fmt::Display> fmt::Display for FrameLabelError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // The cause's own message: the variant only says whose it is.
        match self {
            FrameLabelError::Swath(e) => e.fmt(f),
            FrameLabelError::Label(e) => e.fmt(f),
            FrameLabelError::Visit(e) => e.fmt(f),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> core::error::Error for FrameLabelError<E> {}

/// Labels slices `slices` (all of them: `0..geometry.slice_count()`) of a frame taken at
/// `robot` with its left edge along `left_yaw`: for each slice in order, each range bin in
/// order, the bin's swath goes through [`label_bin`] and `visit` gets the result. Stops at the
/// first error, the visitor's included. Allocates nothing.
#[allow(clippy::too_many_arguments)]
pub fn label_frame<M: LocalCostmap + ?Sized, E>(
    geometry: &PolarGeometry,
    robot: CellIndex,
    left_yaw: f32,
    slices: Range<usize>,
    map: &M,
    classes: &CostClassConfig,
    rule: &LabelConfig,
    mut visit: impl FnMut(FrameBin<'_>) -> Result<(), E>,
) -> Result<(), FrameLabelError<E>> {
    for slice in slices {
        let wedge = geometry
            .slice_wedge(left_yaw, slice)
            .map_err(FrameLabelError::Swath)?;
        for bin in 0..geometry.bin_count() {
            let swath = geometry
                .swath_in_wedge(robot, wedge, bin)
                .map_err(FrameLabelError::Swath)?;
            let label = label_bin(&swath, map, classes, rule).map_err(FrameLabelError::Label)?;
            visit(FrameBin {
                slice,
                bin,
                swath: &swath,
                label,
            })
            .map_err(FrameLabelError::Visit)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{FitamConfig, PolarConfig};
    use crate::polar::PolarGeometry;

    /// A 201 × 201 map centred on the origin, filled by a closure.
    struct FnMap<F: Fn(CellIndex) -> CellObservation>(F);
    impl<F: Fn(CellIndex) -> CellObservation> LocalCostmap for FnMap<F> {
        fn observation(&self, c: CellIndex) -> Option<CellObservation> {
            (c.x.abs() <= 100 && c.y.abs() <= 100).then(|| (self.0)(c))
        }
    }

    fn swath() -> Swath {
        // Slice 0 centred on +x, bin 25–50 m.
        let g = PolarGeometry::new(&PolarConfig::default(), 1.0).unwrap();
        g.swath(CellIndex::new(0, 0), g.slice_width() / 2.0, 0, 0)
            .unwrap()
    }

    #[test]
    fn fastest_class_covering_rho_wins() {
        let cfg = FitamConfig::default();
        let sw = swath();
        // Road (0.2 s/m) on rows y ≥ 1, forest elsewhere: road covers well over 20 %.
        let map = FnMap(|c: CellIndex| CellObservation::Known(if c.y >= 1 { 0.2 } else { 2.0 }));
        let l = label_bin(&sw, &map, &cfg.classes, &cfg.label)
            .unwrap()
            .unwrap();
        assert_eq!(l.class, 2);
        assert_eq!(l.weight, 1.0);
        // A thin road (one row): < 20 % → forest (class 0).
        let map = FnMap(|c: CellIndex| CellObservation::Known(if c.y == 0 { 0.2 } else { 2.0 }));
        assert_eq!(
            label_bin(&sw, &map, &cfg.classes, &cfg.label)
                .unwrap()
                .unwrap()
                .class,
            0
        );
    }

    #[test]
    fn weight_and_denominator_options() {
        let mut cfg = FitamConfig::default();
        let sw = swath();
        // Only cells with x < 33 observed (grass): about a third of the bin.
        let map = FnMap(|c: CellIndex| {
            if c.x < 33 {
                CellObservation::Known(0.5)
            } else {
                CellObservation::Unknown
            }
        });
        let l = label_bin(&sw, &map, &cfg.classes, &cfg.label)
            .unwrap()
            .unwrap();
        assert!(l.weight > 0.2 && l.weight < 0.5, "{}", l.weight);
        assert_eq!(l.class, 1);
        cfg.label.min_weight = 0.6;
        assert_eq!(
            label_bin(&sw, &map, &cfg.classes, &cfg.label).unwrap(),
            None
        );
        // A quarter of the bin observed, a third of that road, the rest grass: over all cells
        // neither reaches ρ_bin (slowest class); over observed cells the road does.
        cfg.label.min_weight = 0.2;
        let map = FnMap(|c: CellIndex| {
            if c.x >= 33 {
                CellObservation::Unknown
            } else if c.y >= 1 {
                CellObservation::Known(0.2)
            } else {
                CellObservation::Known(0.5)
            }
        });
        let all = label_bin(&sw, &map, &cfg.classes, &cfg.label)
            .unwrap()
            .unwrap();
        cfg.label.denominator = LabelDenominator::ObservedCells;
        let obs = label_bin(&sw, &map, &cfg.classes, &cfg.label)
            .unwrap()
            .unwrap();
        assert_eq!(all.class, 0, "no class covers 20 % of all cells");
        assert_eq!(obs.class, 2, "road share of observed cells ≥ 0.2");
    }

    /// label_frame equals the hand loop over (slice, bin), for the whole frame and a part.
    #[test]
    fn label_frame_equals_the_hand_loop() {
        let cfg = FitamConfig::default();
        let g = PolarGeometry::new(&cfg.polar, 1.0).unwrap();
        let (k, b) = (g.slice_count(), g.bin_count());
        // Road along a diagonal band, unknown in one quadrant, grass elsewhere.
        let map = FnMap(|c: CellIndex| {
            if c.x < -20 && c.y < -20 {
                CellObservation::Unknown
            } else if (c.x - c.y).abs() < 15 {
                CellObservation::Known(0.2)
            } else {
                CellObservation::Known(0.5)
            }
        });
        let (robot, yaw) = (CellIndex::new(3, -4), 0.7);
        for slices in [0..k, 5..9] {
            let mut want = [None; 96];
            for slice in slices.clone() {
                let wedge = g.slice_wedge(yaw, slice).unwrap();
                for bin in 0..b {
                    let swath = g.swath_in_wedge(robot, wedge, bin).unwrap();
                    want[slice * b + bin] =
                        Some(label_bin(&swath, &map, &cfg.classes, &cfg.label).unwrap());
                }
            }
            let mut got = [None; 96];
            let mut order = 0;
            label_frame(
                &g,
                robot,
                yaw,
                slices.clone(),
                &map,
                &cfg.classes,
                &cfg.label,
                |fb| {
                    let at = fb.slice * b + fb.bin;
                    assert_eq!(at, slices.start * b + order, "slice-major order");
                    assert_eq!(*fb.swath, g.swath(robot, yaw, fb.slice, fb.bin).unwrap());
                    got[at] = Some(fb.label);
                    order += 1;
                    Ok::<(), ()>(())
                },
            )
            .unwrap();
            assert_eq!(got, want);
            assert_eq!(order, slices.len() * b);
            // Over the whole frame some bins see the road, some only grass.
            let class = |c| {
                got.iter()
                    .any(|l| matches!(l, Some(Some(l)) if l.class == c))
            };
            assert!(slices.start > 0 || (class(2) && class(1)), "{got:?}");
        }
        // Errors: the swath's, the rule's, the visitor's (which stops the loop).
        let nan = label_frame(
            &g,
            robot,
            f32::NAN,
            0..k,
            &map,
            &cfg.classes,
            &cfg.label,
            |_| Ok::<(), ()>(()),
        );
        assert_eq!(nan, Err(FrameLabelError::Swath(SwathError::YawNotFinite)));
        let bad = FnMap(|_| CellObservation::Known(-1.0));
        let invalid = label_frame(&g, robot, yaw, 0..k, &bad, &cfg.classes, &cfg.label, |_| {
            Ok::<(), ()>(())
        });
        assert!(matches!(
            invalid,
            Err(FrameLabelError::Label(LabelError::InvalidCost { .. }))
        ));
        let mut visits = 0;
        let stop = label_frame(&g, robot, yaw, 0..k, &map, &cfg.classes, &cfg.label, |_| {
            visits += 1;
            if visits == 4 { Err("enough") } else { Ok(()) }
        });
        assert_eq!((stop, visits), (Err(FrameLabelError::Visit("enough")), 4));
    }

    #[test]
    fn no_winner_rule_and_errors() {
        let mut cfg = FitamConfig::default();
        cfg.label.min_class_fraction = 0.9;
        let sw = swath();
        let map =
            FnMap(|c: CellIndex| CellObservation::Known(if c.x % 2 == 0 { 0.2 } else { 2.0 }));
        assert_eq!(
            label_bin(&sw, &map, &cfg.classes, &cfg.label)
                .unwrap()
                .unwrap()
                .class,
            0
        );
        cfg.label.no_winner = NoWinnerRule::NoLabel;
        assert_eq!(
            label_bin(&sw, &map, &cfg.classes, &cfg.label).unwrap(),
            None
        );
        let bad = FnMap(|_| CellObservation::Known(f32::NAN));
        assert!(matches!(
            label_bin(&sw, &bad, &cfg.classes, &cfg.label),
            Err(LabelError::InvalidCost { .. })
        ));
    }
}
