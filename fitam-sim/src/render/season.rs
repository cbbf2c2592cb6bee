//! Seasons: appearance shifts of the same world (paper §VI-B, Table IV). A [`Season`] resolves
//! to a [`Palette`], plain data in [`SceneStyle`](super::SceneStyle): per land-cover colour
//! gains, a seeded snow cover whose coverage depends on the cover class, the foliage of tree
//! crowns, and the sky, haze and distant-land colours. Only appearance changes: geometry,
//! occlusion and costs are those of the world.
//!
//! [`Palette::summer`] is the renderer's original palette: every gain 1, no snow, the original
//! foliage and sky, so a summer scene renders byte for byte as before.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::shade::{self, DISTANT_LAND, SKY_HORIZON, SKY_ZENITH};
use crate::world::LandCover;

/// Number of land-cover classes a palette has an entry for (ids 0..=12).
pub const CLASSES: usize = LandCover::ALL.len();

/// A season of the simulator's renderer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Season {
    /// The original palette (green foliage and grass).
    #[default]
    Summer,
    /// Foliage turned yellow, orange and brown; drier grass; a slightly warmer haze.
    Fall,
    /// Snow on open ground (coverage by cover class, seeded patches), bare dark trees, a whiter
    /// sky and haze.
    Winter,
}

impl Season {
    /// Every season, in calendar order from the training season.
    pub const ALL: [Season; 3] = [Season::Summer, Season::Fall, Season::Winter];

    /// Lower-case name (`summer`, `fall`, `winter`), as in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Season::Summer => "summer",
            Season::Fall => "fall",
            Season::Winter => "winter",
        }
    }

    /// The season's palette.
    pub fn palette(self) -> Palette {
        match self {
            Season::Summer => Palette::summer(),
            Season::Fall => Palette::fall(),
            Season::Winter => Palette::winter(),
        }
    }

    /// The default [`SceneStyle`](super::SceneStyle) with this season's palette.
    pub fn style(self) -> super::SceneStyle {
        super::SceneStyle {
            palette: self.palette(),
            ..super::SceneStyle::default()
        }
    }
}

impl fmt::Display for Season {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A season name that is not one of `summer`, `fall`, `winter`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown season {0:?}, expected summer, fall or winter")]
pub struct UnknownSeason(pub String);

impl FromStr for Season {
    type Err = UnknownSeason;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "summer" => Ok(Season::Summer),
            "fall" | "autumn" => Ok(Season::Fall),
            "winter" => Ok(Season::Winter),
            _ => Err(UnknownSeason(s.to_string())),
        }
    }
}

/// How one land-cover class changes with the season.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoverShift {
    /// Per-channel gain on the class's base colour (before lighting), each in [0, 4]; 1 keeps
    /// it. Texture variation (patches, mottling) is kept, since it is multiplied through.
    pub gain: [f32; 3],
    /// Share of the class's open ground under snow, in [0, 1] (0 on occluding classes: snow
    /// lies on open ground only).
    pub snow: f32,
}

impl CoverShift {
    /// No change.
    pub const KEEP: CoverShift = CoverShift {
        gain: [1.0; 3],
        snow: 0.0,
    };
}

/// A season's appearance as data: per land-cover colour gains, a snow cover on open ground
/// whose coverage depends on the cover class (patches seeded by the scene's texture seed), the
/// foliage of tree crowns, and the sky, haze and distant-land colours. Only appearance: geometry,
/// occlusion and costs stay the world's. [`Palette::summer`] is the renderer's original palette
/// (every gain 1, no snow), so a summer scene renders byte for byte as before. Colours are
/// display RGB in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Palette {
    /// Per land-cover class (index = class id), its colour gain and snow coverage.
    pub covers: [CoverShift; CLASSES],
    /// Tree-crown foliage at the dark and light ends of the per-tree tint.
    pub foliage: [[f32; 3]; 2],
    /// Colour of fresh snow.
    pub snow_colour: [f32; 3],
    /// Feature size of the snow patches, metres (> 0).
    pub snow_patch_m: f32,
    /// Sky at the horizon: also the colour distance haze blends towards.
    pub sky_horizon: [f32; 3],
    /// Sky high above the horizon.
    pub sky_zenith: [f32; 3],
    /// Land beyond the last ray sample, before haze.
    pub distant_land: [f32; 3],
}

impl Default for Palette {
    fn default() -> Self {
        Self::summer()
    }
}

/// A [`Palette`] field outside its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("palette: {field} = {value} is out of range, expected {expected}")]
pub struct PaletteError {
    /// The field, e.g. `"covers[2].snow"` or `"sky_horizon[1]"`.
    pub field: String,
    /// Its value.
    pub value: f32,
    /// What it accepts.
    pub expected: &'static str,
}

/// The original crown foliage (dark, light).
const SUMMER_FOLIAGE: [[f32; 3]; 2] = [[0.13, 0.29, 0.10], [0.27, 0.38, 0.13]];

impl Palette {
    /// The renderer's original palette.
    pub fn summer() -> Self {
        Self {
            covers: [CoverShift::KEEP; CLASSES],
            foliage: SUMMER_FOLIAGE,
            snow_colour: [0.93, 0.94, 0.97],
            snow_patch_m: 6.0,
            sky_horizon: SKY_HORIZON,
            sky_zenith: SKY_ZENITH,
            distant_land: DISTANT_LAND,
        }
    }

    /// Fall: foliage yellow/orange/brown, grass and marsh dried, leaf litter on the forest floor.
    pub fn fall() -> Self {
        let mut p = Self::summer();
        let mut set = |c: LandCover, gain: [f32; 3]| {
            p.covers[c as usize] = CoverShift { gain, snow: 0.0 };
        };
        set(LandCover::Grass, [1.6, 0.95, 0.8]);
        set(LandCover::Field, [1.05, 0.88, 0.8]);
        set(LandCover::YoungForest, [2.2, 1.0, 0.75]);
        set(LandCover::Forest, [1.5, 1.0, 0.8]);
        set(LandCover::Marsh, [1.3, 0.95, 0.8]);
        set(LandCover::Tree, [3.0, 1.25, 0.9]);
        set(LandCover::Bush, [2.4, 1.0, 0.8]);
        p.foliage = [[0.45, 0.20, 0.07], [0.82, 0.60, 0.14]];
        p.sky_horizon = [0.82, 0.84, 0.86];
        p.sky_zenith = [0.50, 0.66, 0.86];
        p.distant_land = [0.50, 0.42, 0.26];
        p
    }

    /// Winter: snow on open ground (most on grass and fields, least on roads and under forest),
    /// bare grey-brown trees and bushes, a whiter sky and haze; open water stays water.
    pub fn winter() -> Self {
        let mut p = Self::summer();
        let mut set = |c: LandCover, gain: [f32; 3], snow: f32| {
            p.covers[c as usize] = CoverShift { gain, snow };
        };
        set(LandCover::Road, [1.0, 1.0, 1.0], 0.35);
        set(LandCover::Field, [0.9, 0.8, 0.75], 0.95);
        set(LandCover::Grass, [1.3, 0.75, 0.9], 0.9);
        set(LandCover::YoungForest, [1.1, 0.6, 1.0], 0.7);
        set(LandCover::Forest, [1.0, 0.8, 1.0], 0.45);
        set(LandCover::Marsh, [1.0, 0.85, 0.9], 0.7);
        set(LandCover::Beach, [1.0, 1.0, 1.0], 0.85);
        set(LandCover::Tree, [1.1, 0.6, 1.4], 0.0);
        set(LandCover::Bush, [1.2, 0.6, 1.2], 0.0);
        p.foliage = [[0.16, 0.14, 0.12], [0.30, 0.27, 0.24]];
        p.sky_horizon = [0.88, 0.90, 0.92];
        p.sky_zenith = [0.66, 0.74, 0.84];
        p.distant_land = [0.80, 0.82, 0.85];
        p
    }

    /// Checks every field against its range.
    pub fn validate(&self) -> Result<(), PaletteError> {
        let check = |ok: bool, field: &dyn Fn() -> String, value: f32, expected| {
            if ok {
                Ok(())
            } else {
                Err(PaletteError {
                    field: field(),
                    value,
                    expected,
                })
            }
        };
        let colour = |name: &str, c: [f32; 3]| {
            for (k, v) in c.into_iter().enumerate() {
                check(
                    (0.0..=1.0).contains(&v),
                    &|| format!("{name}[{k}]"),
                    v,
                    "in [0, 1]",
                )?;
            }
            Ok(())
        };
        for (i, s) in self.covers.iter().enumerate() {
            for (k, g) in s.gain.into_iter().enumerate() {
                check(
                    (0.0..=4.0).contains(&g),
                    &|| format!("covers[{i}].gain[{k}]"),
                    g,
                    "in [0, 4]",
                )?;
            }
            let occludes = LandCover::ALL[i].occludes();
            check(
                (0.0..=1.0).contains(&s.snow) && !(occludes && s.snow > 0.0),
                &|| format!("covers[{i}].snow"),
                s.snow,
                "in [0, 1], and 0 on occluding classes",
            )?;
        }
        colour("foliage[0]", self.foliage[0])?;
        colour("foliage[1]", self.foliage[1])?;
        colour("snow_colour", self.snow_colour)?;
        colour("sky_horizon", self.sky_horizon)?;
        colour("sky_zenith", self.sky_zenith)?;
        colour("distant_land", self.distant_land)?;
        check(
            self.snow_patch_m.is_finite() && self.snow_patch_m > 0.0,
            &|| "snow_patch_m".to_string(),
            self.snow_patch_m,
            "a positive number of metres",
        )
    }

    /// Whether the cell colours are left as the original palette makes them.
    pub(crate) fn keeps_cells(&self) -> bool {
        self.covers == [CoverShift::KEEP; CLASSES]
    }

    /// Whether sky and haze are the original ones (the renderer's precomputed sky rows hold).
    pub(crate) fn keeps_sky(&self) -> bool {
        self.sky_horizon == SKY_HORIZON && self.sky_zenith == SKY_ZENITH
    }

    /// The season's colour of a cell of class `class` at world point (x, y) metres, from its
    /// summer colour: the class's gain, then snow where the seeded patch noise falls under the
    /// class's coverage (a soft edge about a tenth of the patch wide).
    pub(crate) fn recolour(&self, class: u8, c: [f32; 3], x: f32, y: f32, salt: u32) -> [f32; 3] {
        let Some(s) = self.covers.get(class as usize) else {
            return c;
        };
        let g = s.gain;
        let c = [
            (c[0] * g[0]).min(1.0),
            (c[1] * g[1]).min(1.0),
            (c[2] * g[2]).min(1.0),
        ];
        if s.snow <= 0.0 {
            return c;
        }
        // fbm concentrates around 0.5: stretch [0.2, 0.8] to [0, 1] so that the coverage reads
        // roughly as a share of the ground.
        let n = ((shade::fbm(x, y, self.snow_patch_m, salt ^ 0x5a0e) - 0.2) / 0.6).clamp(0.0, 1.0);
        let amount = ((s.snow - n) * 6.0 + 0.5).clamp(0.0, 1.0);
        if amount <= 0.0 {
            return c;
        }
        let sparkle = 0.94 + 0.06 * shade::fbm(x, y, 1.5, salt ^ 0x51e7);
        shade::mix(c, shade::scale(self.snow_colour, sparkle), amount)
    }
}
