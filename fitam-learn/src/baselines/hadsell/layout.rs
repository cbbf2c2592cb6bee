//! Distance-normalised bands around the footlines and the patches cut from them.

use std::f32::consts::TAU;

use fitam_core::camera::{CameraIntrinsics, CameraModel, StdTrig};
use fitam_runtime::RgbImage;
use fitam_runtime::model::{IMAGENET_MEAN, IMAGENET_STD};

use super::{CameraError, HadsellConfig, HadsellError, InputError};

/// One distance-normalised band around a footline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// The footline's range, metres.
    pub range_m: f32,
    /// The footline's row (continuous).
    pub footline_row: f32,
    /// Top edge of the band (continuous row).
    pub top: f32,
    /// Height of the band, source rows.
    pub rows: f32,
    /// Width of the band once resampled to `patch_rows` rows, pixels.
    pub width: usize,
    /// Patches cut from it.
    pub patches: usize,
}

/// Where one patch lies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchSite {
    /// Its band (= footline, = range bin of the map update).
    pub band: usize,
    /// Centre column in the source image (continuous).
    pub column: f32,
    /// Clockwise yaw of its centre from the frame's left yaw, radians, in [0, 2π).
    pub yaw_offset: f32,
    /// Yaw bin of the map update.
    pub yaw_bin: usize,
}

/// The bands and patches of every frame of one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct PatchLayout {
    pub(super) camera: CameraIntrinsics,
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) bands: Vec<Band>,
    pub(super) sites: Vec<PatchSite>,
    pub(super) yaw_bins: usize,
    /// `first[yaw_bin · bands + band]`: the first site of that polar bin.
    pub(super) first: Vec<Option<usize>>,
}

impl PatchLayout {
    /// The layout of `cfg`'s footlines on `camera` (a panorama), its maths evaluated with
    /// std's trigonometry ([`StdTrig`]).
    pub fn new(camera: CameraIntrinsics, cfg: &HadsellConfig) -> Result<Self, HadsellError> {
        if camera.model != CameraModel::Panorama {
            return Err(CameraError::NotPanorama(camera.model).into());
        }
        camera
            .validate()
            .map_err(|source| CameraError::Invalid { camera, source })?;
        cfg.validate()?;
        let (rows, cols) = (cfg.patch_rows, cfg.patch_cols);
        let w = camera.width as f32;
        let vertical = camera.rows::<StdTrig>();
        let mut bands = Vec::new();
        for d in cfg.footline_ranges() {
            let footline_row = vertical
                .flat_ground_row(d)
                .map_err(|e| HadsellError::Config {
                    field: e.field,
                    value: e.value.into(),
                    expected: e.expected,
                })?;
            // Elevation of the footline; the band spans `band_height_m` at `d` around it.
            let foot = vertical.flat_ground_slope(d).atan();
            let half = (cfg.band_height_m / d).atan() / 2.0;
            let top = vertical.row_of_slope((foot + half).tan());
            let bottom = vertical.row_of_slope((foot - half).tan());
            if top < 0.0 || bottom > camera.height as f32 {
                return Err(CameraError::BandOutside {
                    range_m: d,
                    top,
                    bottom,
                    rows: camera.height,
                }
                .into());
            }
            let band_rows = bottom - top;
            let width = ((w * rows as f32 / band_rows).round() as usize).max(cols);
            let patches = (width - cols).div_ceil(cols).max(1);
            bands.push(Band {
                range_m: d,
                footline_row,
                top,
                rows: band_rows,
                width,
                patches,
            });
        }
        let yaw_bins = bands[0].patches;
        let dyaw = TAU / yaw_bins as f32;
        let mut sites = Vec::new();
        for (b, band) in bands.iter().enumerate() {
            let (lo, hi) = (cols as f32 / 2.0, band.width as f32 - cols as f32 / 2.0);
            for i in 0..band.patches {
                let c = if band.patches == 1 {
                    (lo + hi) / 2.0
                } else {
                    lo + (hi - lo) * i as f32 / (band.patches - 1) as f32
                };
                let column = c * w / band.width as f32;
                let yaw_offset = camera.column_offset::<StdTrig>(column);
                sites.push(PatchSite {
                    band: b,
                    column,
                    yaw_offset,
                    yaw_bin: ((yaw_offset / dyaw) as usize).min(yaw_bins - 1),
                });
            }
        }
        let nb = bands.len();
        let mut first = vec![None; yaw_bins * nb];
        for (i, s) in sites.iter().enumerate() {
            let slot = &mut first[s.yaw_bin * nb + s.band];
            if slot.is_none() {
                *slot = Some(i);
            }
        }
        Ok(Self {
            camera,
            rows,
            cols,
            bands,
            sites,
            yaw_bins,
            first,
        })
    }

    /// The camera.
    pub fn camera(&self) -> &CameraIntrinsics {
        &self.camera
    }

    /// The bands, nearest first.
    pub fn bands(&self) -> &[Band] {
        &self.bands
    }

    /// Every patch, band by band.
    pub fn sites(&self) -> &[PatchSite] {
        &self.sites
    }

    /// Yaw bins of the map update (the nearest band's patch count).
    pub fn yaw_bins(&self) -> usize {
        self.yaw_bins
    }

    /// Patch size (rows, columns).
    pub fn patch_size(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Values per patch (rows · cols · 3).
    pub fn patch_len(&self) -> usize {
        self.rows * self.cols * 3
    }

    /// The first patch of polar bin (`yaw_bin`, `band`), the one the map update reads.
    pub fn first_site(&self, yaw_bin: usize, band: usize) -> Option<usize> {
        if band >= self.bands.len() {
            return None;
        }
        self.first
            .get(yaw_bin * self.bands.len() + band)
            .copied()
            .flatten()
    }

    /// Appends the normalised HWC pixels of patch `site` of `image` (ImageNet normalisation),
    /// resampled from its band: each output pixel averages a grid of bilinear samples over
    /// its footprint (columns wrap around the panorama).
    pub fn extract(
        &self,
        image: &RgbImage,
        site: usize,
        out: &mut Vec<f32>,
    ) -> Result<(), HadsellError> {
        let (w, h) = (image.width as usize, image.height as usize);
        if image.width != self.camera.width || image.height != self.camera.height {
            return Err(InputError::ImageSize {
                width: image.width,
                height: image.height,
                camera_width: self.camera.width,
                camera_height: self.camera.height,
            }
            .into());
        }
        fitam_runtime::RgbView::from(image)
            .check()
            .map_err(InputError::ImageData)?;
        let s = self.sites.get(site).ok_or(InputError::NoSuchPatch {
            site,
            sites: self.sites.len(),
        })?;
        let band = &self.bands[s.band];
        let sy = band.rows / self.rows as f32;
        let sx = w as f32 / band.width as f32;
        let (ny, nx) = (sy.ceil().max(1.0) as usize, sx.ceil().max(1.0) as usize);
        let left = s.column - sx * self.cols as f32 / 2.0;
        let scale: [f32; 3] = core::array::from_fn(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
        let shift: [f32; 3] = core::array::from_fn(|c| IMAGENET_MEAN[c] / IMAGENET_STD[c]);
        let px = |x: usize, y: usize| &image.data[(y * w + x) * 3..][..3];
        let norm = 1.0 / (nx * ny) as f32;
        for i in 0..self.rows {
            for j in 0..self.cols {
                let mut acc = [0f32; 3];
                for a in 0..ny {
                    let y = band.top + sy * (i as f32 + (a as f32 + 0.5) / ny as f32);
                    let yc = (y - 0.5).clamp(0.0, (h - 1) as f32);
                    let y0 = yc.floor() as usize;
                    let y1 = (y0 + 1).min(h - 1);
                    let fy = yc - y0 as f32;
                    for b in 0..nx {
                        let x = left + sx * (j as f32 + (b as f32 + 0.5) / nx as f32) - 0.5;
                        let x = x.rem_euclid(w as f32);
                        let x0 = (x.floor() as usize).min(w - 1);
                        let x1 = (x0 + 1) % w;
                        let fx = x - x0 as f32;
                        for (c, v) in acc.iter_mut().enumerate() {
                            let top = px(x0, y0)[c] as f32 * (1.0 - fx) + px(x1, y0)[c] as f32 * fx;
                            let bot = px(x0, y1)[c] as f32 * (1.0 - fx) + px(x1, y1)[c] as f32 * fx;
                            *v += top * (1.0 - fy) + bot * fy;
                        }
                    }
                }
                for c in 0..3 {
                    out.push(acc[c] * norm * scale[c] - shift[c]);
                }
            }
        }
        Ok(())
    }
}
