//! Wall time of one default panorama (single thread) on a seeded 1 km demo world with forests,
//! roads, buildings, lakes, bushes and rocks; flat (as the authors' worlds) and with rolling
//! hills. Each iteration renders the next of 16 seeded viewpoints on open ground into a reused
//! buffer, so the figure is the mean over varied views (open fields, forest edges, lakes).

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use fitam_sim::render::{Image, PanoramaConfig, Renderer, Scene, demo};

fn panorama(c: &mut Criterion) {
    let config = PanoramaConfig::default();
    let renderer = Renderer::new(config).unwrap();
    let mut group = c.benchmark_group("render_panorama");
    for hills in [false, true] {
        let world = demo::demo_world(7, 1000, hills);
        let scene = Scene::new(&world).unwrap();
        let poses = demo::demo_viewpoints(&world, 16, 5);
        let mut out = Image::default();
        let mut k = 0;
        let name = format!(
            "{}x{}_1km_{}",
            config.camera.width,
            config.camera.height,
            if hills { "hills" } else { "flat" }
        );
        group.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % poses.len();
                renderer.render_into(&scene, poses[k], 0, &mut out).unwrap();
                black_box(&out.rgb);
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    targets = panorama
}
criterion_main!(benches);
