//! `fitam world` and `fitam render`: generated worlds and their panoramas.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use fitam_core::Pose;
use fitam_sim::render::{PanoramaConfig, Renderer, Scene};
use fitam_sim::world;
use fitam_sim::worldgen::{WorldConfig, generate};

#[derive(clap::Args)]
pub struct WorldArgs {
    /// Side length, metres.
    #[arg(long, default_value_t = 1000.0)]
    pub size: f32,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Terrain relief amplitude, metres (0 = flat).
    #[arg(long, default_value_t = 0.0)]
    pub relief: f32,
    /// Output folder.
    #[arg(long, default_value = "out/world")]
    pub out: PathBuf,
}

/// `fitam world`.
pub fn world(args: WorldArgs) -> Result<()> {
    let WorldArgs {
        size,
        seed,
        relief,
        out,
    } = args;

    let cfg = WorldConfig::square(size, seed).with_relief(relief);
    let t = Instant::now();
    let w = generate(&cfg)?;
    world::save_with_config(&w, Some(&cfg), &out)?;
    world::preview_png(&w, out.join("preview.png"))?;
    println!("{}", w.summary());
    println!(
        "generated in {:.2} s, saved to {}",
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct RenderArgs {
    /// World folder (from `fitam world`).
    pub world: PathBuf,
    /// Camera x, metres.
    #[arg(long)]
    pub x: f32,
    /// Camera y, metres.
    #[arg(long)]
    pub y: f32,
    /// Yaw of the panorama's column 0, radians.
    #[arg(long, default_value_t = 0.0)]
    pub yaw: f32,
    /// Season of the palette (summer, fall, winter).
    #[arg(long, default_value_t = fitam_sim::render::Season::Summer)]
    pub season: fitam_sim::render::Season,
    /// Output PNG.
    #[arg(long, default_value = "out/panorama.png")]
    pub out: PathBuf,
}

/// `fitam render`.
pub fn render(args: RenderArgs) -> Result<()> {
    let RenderArgs {
        world: dir,
        x,
        y,
        yaw,
        season,
        out,
    } = args;

    let w = world::load(&dir)?;
    // The renderer checks the camera against the world, and says its bounds.
    let scene = Scene::with_style(&w, &season.style())?;
    let renderer = Renderer::new(PanoramaConfig::default())?;
    let img = renderer.render(&scene, Pose::new(x, y, yaw), 0)?;
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    img.save_png(&out)?;
    println!("wrote {} ({}×{})", out.display(), img.width, img.height);
    Ok(())
}
