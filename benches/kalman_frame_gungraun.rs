//! Deterministic instruction counts of the far-field update (CI gate: see
//! `benches/check_instructions.py` and `benches/gungraun-baseline.json`).

mod common;

use std::hint::black_box;

use gungraun::{library_benchmark, library_benchmark_group, main};

#[library_benchmark]
#[bench::default_frame(setup = common::frame_input)]
fn far_field_frame(mut input: common::FrameInput) -> usize {
    black_box(common::far_field_step(black_box(&mut input)))
}

library_benchmark_group!(name = kalman; benchmarks = far_field_frame);
main!(library_benchmark_groups = kalman);
