//! Configuration of the far-field pipeline, validated once at load.
//!
//! Defaults reproduce the paper's simulated configuration and the authors' code
//! (`radial_map_config.json`): range edges 25/50/75/100 m, 32 slices of 2π/32, three cost
//! classes with speed edges 0/1.1/3.5/5 m/s and representative speeds 0.5/2.25/4.25 m/s,
//! ρ_bin = 0.2, Q = 0.001, σ²_th = 0.4, initial mean 1.0 s/m, initial variance 0.4, local radius
//! 25 m, 1 m cells, robot max speed 5 m/s.

use core::f32::consts::TAU;
use core::fmt;

use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::cost::VarianceModel;

/// Most range bins B a configuration may have.
pub const MAX_RANGE_BINS: usize = 16;
/// Most cost classes G a configuration may have.
pub const MAX_CLASSES: usize = 8;
/// Most image slices K per frame.
pub const MAX_SLICES: usize = 256;
/// Largest outer range in cells (r_max / resolution). Keeps squared cell distances exact in
/// `f32` (2 · 2048² < 2²⁴), which the swath rule relies on.
pub const MAX_RANGE_CELLS: f32 = 2048.0;

/// Tolerance used when K = ceil(FOV / Δθ) is computed, so that 2π / (2π/32) gives 32 and not 33
/// because of rounding.
const SLICE_COUNT_TOLERANCE: f32 = 1e-4;

/// What the camera sees, which fixes the slice count K.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum CameraModel {
    /// A 360° panorama; column 0 looks along the frame's left yaw, columns run clockwise.
    Panorama,
    /// A forward pinhole camera with the given horizontal field of view (radians, in (0, π)).
    Forward {
        /// Horizontal field of view in radians.
        fov: f32,
    },
}

impl CameraModel {
    /// Horizontal field of view in radians (2π for a panorama).
    pub fn fov(&self) -> f32 {
        match *self {
            CameraModel::Panorama => TAU,
            CameraModel::Forward { fov } => fov,
        }
    }
}

/// Polar far-field geometry: range bins and angular slices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolarConfig {
    /// Range-bin edges in metres, strictly increasing; B = len − 1 bins.
    pub range_edges: Vec<f32, { MAX_RANGE_BINS + 1 }>,
    /// Angular width Δθ of one slice (and of its polar bins), radians, in (0, 2π].
    pub slice_width: f32,
    /// Camera model, which fixes K.
    pub camera: CameraModel,
}

impl PolarConfig {
    /// Number of range bins B.
    pub fn range_bin_count(&self) -> usize {
        self.range_edges.len().saturating_sub(1)
    }

    /// Number of slices K = ceil(FOV / Δθ).
    pub fn slice_count(&self) -> usize {
        let ratio = self.camera.fov() / self.slice_width;
        libm::ceilf(ratio - SLICE_COUNT_TOLERANCE) as usize
    }

    /// Outer edge of the last range bin, metres.
    pub fn max_range(&self) -> f32 {
        self.range_edges.last().copied().unwrap_or(0.0)
    }
}

impl Default for PolarConfig {
    fn default() -> Self {
        Self {
            range_edges: Vec::from_slice(&[25.0, 50.0, 75.0, 100.0]).expect("4 ≤ capacity"),
            slice_width: TAU / 32.0,
            camera: CameraModel::Panorama,
        }
    }
}

/// Cost classes: speed intervals and the representative speed each class stands for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostClassConfig {
    /// Speed edges in m/s, strictly increasing, first ≥ 0; class c covers
    /// `[edges[c], edges[c+1])`. G = len − 1 classes, slowest first.
    pub speed_edges: Vec<f32, { MAX_CLASSES + 1 }>,
    /// Representative speed of each class (m/s); the cost written for class c is 1 / speed.
    pub speeds: Vec<f32, MAX_CLASSES>,
    /// How a class distribution's spread becomes the measurement variance R.
    pub variance_model: VarianceModel,
}

impl Default for CostClassConfig {
    fn default() -> Self {
        Self {
            speed_edges: Vec::from_slice(&[0.0, 1.1, 3.5, 5.0]).expect("4 ≤ capacity"),
            speeds: Vec::from_slice(&[0.5, 2.25, 4.25]).expect("3 ≤ capacity"),
            variance_model: VarianceModel::OneMinusMax,
        }
    }
}

/// Parameters of the per-cell 1-D Kalman filter and the planning view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusionConfig {
    /// Process noise Q added to every unfrozen cell once per update step (s²/m²).
    pub process_noise: f32,
    /// σ²_th: a cell enters the planning view only when its variance is ≤ this.
    pub variance_threshold: f32,
    /// Mean of a cell nothing has observed yet (s/m).
    pub initial_mean: f32,
    /// Variance of a cell nothing has observed yet.
    pub initial_variance: f32,
    /// Cost the planner assumes for cells it knows nothing confident about (s/m).
    pub unknown_cost: f32,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            process_noise: 0.001,
            variance_threshold: 0.4,
            initial_mean: 1.0,
            initial_variance: 0.4,
            unknown_cost: 1.0,
        }
    }
}

/// Which cells of a polar bin the class fractions are taken over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum LabelDenominator {
    /// All bin cells inside the map, unknown ones included (the authors' code; default).
    AllCells,
    /// Only the observed cells of the bin.
    ObservedCells,
}

/// What a bin is labelled when no class covers ρ_bin of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum NoWinnerRule {
    /// Label it with the slowest class (the authors' code; default).
    SlowestClass,
    /// Give it no label (the paper's text).
    NoLabel,
}

/// The self-supervised label rule (paper §IV-B, reference `reduce_speed_to_class`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelConfig {
    /// ρ_bin: the fastest class covering at least this fraction of the bin wins.
    pub min_class_fraction: f32,
    /// Minimum observed fraction (the label's weight) for a label to be given.
    pub min_weight: f32,
    /// Denominator of the class fractions.
    pub denominator: LabelDenominator,
    /// What happens when no class reaches ρ_bin.
    pub no_winner: NoWinnerRule,
}

impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            min_class_fraction: 0.2,
            min_weight: 0.2,
            denominator: LabelDenominator::AllCells,
            no_winner: NoWinnerRule::SlowestClass,
        }
    }
}

/// Metric grid parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapConfig {
    /// Cell edge length in metres.
    pub resolution: f32,
    /// Radius of the local (ground-truth) sensor horizon in metres.
    pub local_radius: f32,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            resolution: 1.0,
            local_radius: 25.0,
        }
    }
}

/// The whole far-field configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitamConfig {
    /// Range bins and slices.
    pub polar: PolarConfig,
    /// Cost classes.
    pub classes: CostClassConfig,
    /// Kalman fusion and planning view.
    pub fusion: FusionConfig,
    /// Label rule.
    pub label: LabelConfig,
    /// Grid.
    pub map: MapConfig,
    /// Fastest the robot drives, m/s; 1 / this is the lowest cost any cell can have.
    pub robot_max_speed: f32,
}

impl Default for FitamConfig {
    fn default() -> Self {
        Self {
            polar: PolarConfig::default(),
            classes: CostClassConfig::default(),
            fusion: FusionConfig::default(),
            label: LabelConfig::default(),
            map: MapConfig::default(),
            robot_max_speed: 5.0,
        }
    }
}

/// Why a configuration was rejected. Every variant names the offending field by its path in
/// the configuration (for example `polar.range_edges[2]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConfigError {
    /// A value is NaN or infinite where a finite number is required.
    NotFinite {
        /// Field path.
        field: &'static str,
        /// Index within the field, for lists.
        index: Option<usize>,
    },
    /// A list of edges is not strictly increasing at `index` (`edges[index] ≤ edges[index − 1]`).
    NotIncreasing {
        /// Field path.
        field: &'static str,
        /// First index that does not increase.
        index: usize,
    },
    /// A list has too few or too many entries.
    WrongLength {
        /// Field path.
        field: &'static str,
        /// Entries found.
        found: usize,
        /// Smallest allowed.
        min: usize,
        /// Largest allowed.
        max: usize,
    },
    /// A scalar lies outside its allowed range.
    OutOfRange {
        /// Field path.
        field: &'static str,
        /// Index within the field, for lists.
        index: Option<usize>,
        /// The rejected value.
        value: f32,
        /// What was expected, in words.
        expected: &'static str,
    },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let at = |f: &mut fmt::Formatter<'_>, field: &str, index: Option<usize>| match index {
            Some(i) => write!(f, "`{field}[{i}]`"),
            None => write!(f, "`{field}`"),
        };
        match *self {
            ConfigError::NotFinite { field, index } => {
                write!(f, "config: ")?;
                at(f, field, index)?;
                write!(f, " must be a finite number")
            }
            ConfigError::NotIncreasing { field, index } => write!(
                f,
                "config: `{field}` must be strictly increasing, but entry {index} is not larger than entry {}",
                index - 1
            ),
            ConfigError::WrongLength {
                field,
                found,
                min,
                max,
            } => write!(
                f,
                "config: `{field}` has {found} entries, expected between {min} and {max}"
            ),
            ConfigError::OutOfRange {
                field,
                index,
                value,
                expected,
            } => {
                write!(f, "config: ")?;
                at(f, field, index)?;
                write!(f, " = {value} is out of range: expected {expected}")
            }
        }
    }
}

impl core::error::Error for ConfigError {}

fn finite(field: &'static str, index: Option<usize>, v: f32) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::NotFinite { field, index })
    }
}

fn check(
    ok: bool,
    field: &'static str,
    index: Option<usize>,
    value: f32,
    expected: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            field,
            index,
            value,
            expected,
        })
    }
}

fn increasing_edges(field: &'static str, edges: &[f32], max: usize) -> Result<(), ConfigError> {
    if edges.len() < 2 || edges.len() > max {
        return Err(ConfigError::WrongLength {
            field,
            found: edges.len(),
            min: 2,
            max,
        });
    }
    for (i, &e) in edges.iter().enumerate() {
        finite(field, Some(i), e)?;
        if i > 0 && e <= edges[i - 1] {
            return Err(ConfigError::NotIncreasing { field, index: i });
        }
    }
    Ok(())
}

impl FitamConfig {
    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.map.validate()?;
        self.polar.validate(self.map.resolution)?;
        // A panorama's K slices must cover the ring once: with a Δθ that does not divide 2π the
        // last slice overlaps the first and the overlap is fused twice per frame. The geometry
        // itself handles overlapping slices (`PolarGeometry` accepts them); a configuration of
        // the far field must not ask for them.
        let k = self.polar.slice_count();
        check(
            self.polar.camera != CameraModel::Panorama
                || libm::fabsf(k as f32 * self.polar.slice_width - TAU)
                    <= SLICE_COUNT_TOLERANCE * TAU,
            "polar.slice_width",
            None,
            self.polar.slice_width,
            "2π / K for a panorama, so that its K slices cover the ring once",
        )?;
        finite("robot_max_speed", None, self.robot_max_speed)?;
        check(
            self.robot_max_speed > 0.0,
            "robot_max_speed",
            None,
            self.robot_max_speed,
            "> 0 m/s",
        )?;
        self.classes.validate(self.robot_max_speed)?;
        self.fusion.validate()?;
        self.label.validate()?;
        Ok(())
    }
}

impl MapConfig {
    /// Checks resolution and local radius.
    pub fn validate(&self) -> Result<(), ConfigError> {
        finite("map.resolution", None, self.resolution)?;
        check(
            self.resolution > 0.0,
            "map.resolution",
            None,
            self.resolution,
            "> 0 m",
        )?;
        finite("map.local_radius", None, self.local_radius)?;
        check(
            self.local_radius >= 0.0,
            "map.local_radius",
            None,
            self.local_radius,
            "≥ 0 m",
        )
    }
}

impl PolarConfig {
    /// Checks edges, slice width and camera; `resolution` bounds the largest range in cells.
    pub fn validate(&self, resolution: f32) -> Result<(), ConfigError> {
        increasing_edges("polar.range_edges", &self.range_edges, MAX_RANGE_BINS + 1)?;
        check(
            self.range_edges[0] >= 0.0,
            "polar.range_edges",
            Some(0),
            self.range_edges[0],
            "≥ 0 m",
        )?;
        let last = self.range_edges.len() - 1;
        check(
            self.max_range() / resolution <= MAX_RANGE_CELLS,
            "polar.range_edges",
            Some(last),
            self.max_range(),
            "at most 2048 cells (r_max / map.resolution)",
        )?;
        finite("polar.slice_width", None, self.slice_width)?;
        check(
            self.slice_width > 0.0 && self.slice_width <= TAU,
            "polar.slice_width",
            None,
            self.slice_width,
            "in (0, 2π] radians",
        )?;
        if let CameraModel::Forward { fov } = self.camera {
            finite("polar.camera.fov", None, fov)?;
            check(
                fov > 0.0 && fov < core::f32::consts::PI,
                "polar.camera.fov",
                None,
                fov,
                "in (0, π) radians for a forward pinhole camera",
            )?;
        }
        let k = self.slice_count();
        check(
            k <= MAX_SLICES,
            "polar.slice_width",
            None,
            self.slice_width,
            "wide enough that FOV / Δθ gives at most 256 slices",
        )
    }
}

impl CostClassConfig {
    /// Number of classes G.
    pub fn class_count(&self) -> usize {
        self.speeds.len()
    }

    /// Checks edges, speeds and the variance model against the robot's top speed.
    pub fn validate(&self, robot_max_speed: f32) -> Result<(), ConfigError> {
        const EDGES: &str = "classes.speed_edges";
        const SPEEDS: &str = "classes.speeds";
        increasing_edges(EDGES, &self.speed_edges, MAX_CLASSES + 1)?;
        let g = self.speed_edges.len() - 1;
        if g < 2 {
            return Err(ConfigError::WrongLength {
                field: EDGES,
                found: self.speed_edges.len(),
                min: 3,
                max: MAX_CLASSES + 1,
            });
        }
        check(
            self.speed_edges[0] >= 0.0,
            EDGES,
            Some(0),
            self.speed_edges[0],
            "≥ 0 m/s",
        )?;
        check(
            self.speed_edges[g] <= robot_max_speed * (1.0 + 1e-6),
            EDGES,
            Some(g),
            self.speed_edges[g],
            "≤ robot_max_speed",
        )?;
        if self.speeds.len() != g {
            return Err(ConfigError::WrongLength {
                field: SPEEDS,
                found: self.speeds.len(),
                min: g,
                max: g,
            });
        }
        for (c, &v) in self.speeds.iter().enumerate() {
            finite(SPEEDS, Some(c), v)?;
            check(
                v > 0.0 && v >= self.speed_edges[c] && v <= self.speed_edges[c + 1],
                SPEEDS,
                Some(c),
                v,
                "> 0 and inside its class's speed edges [edges[c], edges[c+1]]",
            )?;
        }
        match self.variance_model {
            VarianceModel::OneMinusMax => Ok(()),
            VarianceModel::Entropy { scale } => {
                finite("classes.variance_model.scale", None, scale)?;
                check(
                    scale > 0.0,
                    "classes.variance_model.scale",
                    None,
                    scale,
                    "> 0",
                )
            }
        }
    }
}

impl FusionConfig {
    /// Checks the filter parameters.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fields = [
            ("fusion.process_noise", self.process_noise),
            ("fusion.variance_threshold", self.variance_threshold),
            ("fusion.initial_mean", self.initial_mean),
            ("fusion.initial_variance", self.initial_variance),
            ("fusion.unknown_cost", self.unknown_cost),
        ];
        for (field, v) in fields {
            finite(field, None, v)?;
            check(v >= 0.0, field, None, v, "≥ 0")?;
        }
        check(
            self.unknown_cost > 0.0,
            "fusion.unknown_cost",
            None,
            self.unknown_cost,
            "> 0 s/m",
        )?;
        // At σ²_th = 0 no far-field estimate could ever be confident.
        check(
            self.variance_threshold > 0.0,
            "fusion.variance_threshold",
            None,
            self.variance_threshold,
            "> 0",
        )?;
        // A never-observed cell must not count as confident. At P₀ = σ²_th (the reference's
        // 0.4) it does not: process noise raises P above σ²_th before any map is read.
        check(
            self.initial_variance >= self.variance_threshold,
            "fusion.initial_variance",
            None,
            self.initial_variance,
            "≥ fusion.variance_threshold, so that never-observed cells are not confident",
        )
    }
}

impl LabelConfig {
    /// Checks the label thresholds.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fields = [
            ("label.min_class_fraction", self.min_class_fraction),
            ("label.min_weight", self.min_weight),
        ];
        for (field, v) in fields {
            finite(field, None, v)?;
            check((0.0..=1.0).contains(&v), field, None, v, "in [0, 1]")?;
        }
        check(
            self.min_class_fraction > 0.0,
            "label.min_class_fraction",
            None,
            self.min_class_fraction,
            "> 0 (some class must cover part of the bin)",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_valid() {
        let c = FitamConfig::default();
        c.validate().unwrap();
        assert_eq!(c.polar.range_bin_count(), 3);
        assert_eq!(c.polar.slice_count(), 32);
        assert_eq!(c.classes.class_count(), 3);
    }

    #[test]
    fn slice_count_for_forward_camera_rounds_up() {
        let mut p = PolarConfig::default();
        p.slice_width = core::f32::consts::PI / 20.0;
        p.camera = CameraModel::Forward { fov: 1.2 };
        // 1.2 / 0.157 = 7.64 → 8
        assert_eq!(p.slice_count(), 8);
        p.camera = CameraModel::Forward {
            fov: core::f32::consts::PI / 2.0,
        };
        assert_eq!(p.slice_count(), 10);
    }

    #[test]
    fn rejects_non_increasing_range_edges_naming_the_field() {
        let mut c = FitamConfig::default();
        c.polar.range_edges = Vec::from_slice(&[25.0, 50.0, 50.0]).unwrap();
        let e = c.validate().unwrap_err();
        assert_eq!(
            e,
            ConfigError::NotIncreasing {
                field: "polar.range_edges",
                index: 2
            }
        );
        let mut s = heapless::String::<200>::new();
        core::fmt::write(&mut s, format_args!("{e}")).unwrap();
        assert!(s.contains("polar.range_edges"), "{s}");
    }

    #[test]
    fn rejects_nan_edge() {
        let mut c = FitamConfig::default();
        c.classes.speed_edges[1] = f32::NAN;
        assert_eq!(
            c.validate(),
            Err(ConfigError::NotFinite {
                field: "classes.speed_edges",
                index: Some(1)
            })
        );
    }

    #[test]
    fn rejects_bad_slice_width() {
        for w in [0.0, -0.1, 7.0] {
            let mut c = FitamConfig::default();
            c.polar.slice_width = w;
            assert!(
                matches!(
                    c.validate(),
                    Err(ConfigError::OutOfRange {
                        field: "polar.slice_width",
                        ..
                    })
                ),
                "{w}"
            );
        }
    }

    #[test]
    fn rejects_two_few_classes_and_speeds_outside_edges() {
        let mut c = FitamConfig::default();
        c.classes.speed_edges = Vec::from_slice(&[0.0, 5.0]).unwrap();
        c.classes.speeds = Vec::from_slice(&[1.0]).unwrap();
        assert!(matches!(
            c.validate(),
            Err(ConfigError::WrongLength {
                field: "classes.speed_edges",
                ..
            })
        ));
        let mut c = FitamConfig::default();
        c.classes.speeds[1] = 4.0; // class 1 spans [1.1, 3.5)
        assert!(matches!(
            c.validate(),
            Err(ConfigError::OutOfRange {
                field: "classes.speeds",
                index: Some(1),
                ..
            })
        ));
    }

    /// Issue 16: `initial_variance` 0.3 or 0.0 (below σ²_th = 0.4) published never-observed
    /// cells as confident, and `variance_threshold` 0 passed.
    #[test]
    fn rejects_variances_that_make_unobserved_cells_confident() {
        for v in [0.3, 0.0] {
            let mut c = FitamConfig::default();
            c.fusion.initial_variance = v;
            assert!(matches!(
                c.validate(),
                Err(ConfigError::OutOfRange {
                    field: "fusion.initial_variance",
                    ..
                })
            ));
        }
        let mut c = FitamConfig::default();
        c.fusion.variance_threshold = 0.0;
        assert!(matches!(
            c.validate(),
            Err(ConfigError::OutOfRange {
                field: "fusion.variance_threshold",
                ..
            })
        ));
        // The reference's P₀ = σ²_th stays valid.
        let c = FitamConfig::default();
        assert_eq!(c.fusion.initial_variance, c.fusion.variance_threshold);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn rejects_negative_process_noise_and_bad_label_fraction() {
        let mut c = FitamConfig::default();
        c.fusion.process_noise = -1e-3;
        assert!(matches!(
            c.validate(),
            Err(ConfigError::OutOfRange {
                field: "fusion.process_noise",
                ..
            })
        ));
        let mut c = FitamConfig::default();
        c.label.min_class_fraction = 1.5;
        assert!(matches!(
            c.validate(),
            Err(ConfigError::OutOfRange {
                field: "label.min_class_fraction",
                ..
            })
        ));
    }

    #[test]
    fn rejects_edges_beyond_robot_speed() {
        let mut c = FitamConfig::default();
        c.robot_max_speed = 4.0;
        assert!(matches!(
            c.validate(),
            Err(ConfigError::OutOfRange {
                field: "classes.speed_edges",
                index: Some(3),
                ..
            })
        ));
    }
}
