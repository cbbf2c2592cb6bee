//! Held-out scoring of a trained model on simulated worlds labelled from their true maps.

use fitam_core::config::FitamConfig;
use fitam_core::label::label_frame;
use fitam_core::{CellIndex, PolarGeometry, Pose};
use fitam_learn::weighted_auc;
use fitam_runtime::{FarFieldModel, ModelMetrics, RgbImage};
use fitam_sim::eval::TrueMap;
use fitam_sim::render::{PanoramaConfig, Renderer, Scene};
use fitam_sim::world::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::drive_log::to_rgb;

/// Channel rotation RGB → GBR: vegetation turns red and sky green — imagery unlike any
/// training world, for the out-of-distribution check.
pub fn out_of_distribution(image: &mut RgbImage) {
    for px in image.data.chunks_exact_mut(3) {
        px.rotate_left(1);
    }
}

/// Scores `model` on held-out worlds: at `poses_per_world` random traversable poses each, a
/// panorama's K slices are labelled from the true map by the label rule and predicted; the
/// per-bin class-weighted ROC AUC follows (paper Table IV), and the mean ensemble confidence
/// in distribution and on channel-rotated panoramas for all members and for one (paper: the
/// ensemble's confidence drops more out of distribution).
pub fn heldout_metrics(
    model: &FarFieldModel,
    worlds: &[&World],
    panorama: PanoramaConfig,
    fitam: &FitamConfig,
    poses_per_world: usize,
    seed: u64,
) -> anyhow::Result<ModelMetrics> {
    let renderer = Renderer::new(panorama)?;
    let geometry = PolarGeometry::new(&fitam.polar, fitam.map.resolution)?;
    let (b, g) = (geometry.bin_count(), fitam.classes.class_count());
    let columns = model.frame_columns();
    let mut probs: Vec<Vec<f32>> = vec![Vec::new(); b];
    let mut labels: Vec<Vec<u8>> = vec![Vec::new(); b];
    let (mut conf_in, mut conf_ood_all, mut conf_ood_one, mut n_conf) = (0.0, 0.0, 0.0, 0usize);
    let mean_conf = |p: &[f32]| -> f64 {
        p.chunks_exact(g)
            .map(|d| d.iter().copied().fold(0.0f32, f32::max) as f64)
            .sum::<f64>()
    };
    for (wi, world) in worlds.iter().enumerate() {
        let scene = Scene::new(world)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(wi as u64));
        let margin = 110.0;
        let mut taken = 0;
        for _ in 0..poses_per_world * 50 {
            if taken == poses_per_world {
                break;
            }
            let (wm, hm) = (
                world.width as f32 * world.resolution,
                world.height as f32 * world.resolution,
            );
            if wm <= 2.0 * margin || hm <= 2.0 * margin {
                anyhow::bail!("held-out world is too small for 100 m of far field");
            }
            let x = rng.random_range(margin..wm - margin);
            let y = rng.random_range(margin..hm - margin);
            let robot = CellIndex::containing(x, y, world.resolution)?;
            if !world.cost_at(robot).is_some_and(f32::is_finite) {
                continue;
            }
            taken += 1;
            let (px, py) = robot.centre(world.resolution);
            let yaw = rng.random_range(0.0..std::f32::consts::TAU);
            // The camera looks along `yaw`; a forward camera's left edge is half its FOV left.
            let left_yaw = renderer.left_yaw(yaw);
            let image = to_rgb(renderer.render(&scene, Pose::new(px, py, yaw), 0)?);
            let p = model.predict(&image, &columns, None)?;
            label_frame(
                &geometry,
                robot,
                left_yaw,
                0..columns.len(),
                &TrueMap(world),
                &fitam.classes,
                &fitam.label,
                |fb| {
                    if let Some(l) = fb.label {
                        let at = (fb.slice * b + fb.bin) * g;
                        probs[fb.bin].extend_from_slice(&p[at..at + g]);
                        labels[fb.bin].push(l.class);
                    }
                    Ok::<(), std::convert::Infallible>(())
                },
            )
            .map_err(|e| anyhow::anyhow!("labelling a held-out panorama: {e}"))?;
            let mut ood = image.clone();
            out_of_distribution(&mut ood);
            conf_in += mean_conf(&p);
            conf_ood_all += mean_conf(&model.predict(&ood, &columns, None)?);
            conf_ood_one += mean_conf(&model.predict(&ood, &columns, Some(1))?);
            n_conf += p.len() / g;
        }
    }
    let n = n_conf.max(1) as f64;
    Ok(ModelMetrics {
        auc_per_bin: (0..b)
            .map(|k| weighted_auc(&probs[k], &labels[k], g))
            .collect(),
        samples_per_bin: labels.iter().map(Vec::len).collect(),
        confusion_per_bin: (0..b)
            .map(|k| {
                let mut m = vec![vec![0usize; g]; g];
                for (d, &l) in probs[k].chunks_exact(g).zip(&labels[k]) {
                    let pred = (0..g).fold(0, |best, c| if d[c] > d[best] { c } else { best });
                    m[l as usize][pred] += 1;
                }
                m
            })
            .collect(),
        confidence_in_distribution: Some(conf_in / n),
        confidence_ood_all_members: Some(conf_ood_all / n),
        confidence_ood_one_member: Some(conf_ood_one / n),
    })
}
