//! Wall time of the far-field update on this machine (local figures; CI gates on gungraun).

mod common;

use criterion::{Criterion, criterion_group, criterion_main};

fn far_field(c: &mut Criterion) {
    let mut input = common::frame_input();
    // The same grid keeps absorbing the same frame: each iteration is one full update step
    // over the same ~29.5k cells, as on a robot standing still.
    c.bench_function("far_field_frame_1000x1000_32x3", |b| {
        b.iter(|| common::far_field_step(&mut input))
    });
    let mut input = common::frame_input();
    c.bench_function("process_noise_step_1000x1000", |b| {
        b.iter(|| input.grid.process_noise_step())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(4));
    targets = far_field
}
criterion_main!(benches);
