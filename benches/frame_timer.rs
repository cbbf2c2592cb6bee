//! Times the far-field frame of `benches/kalman_frame_*` in blocks, for
//! `benches/side_by_side.py`: prints the median µs per frame over `BLOCKS` blocks of `FRAMES`
//! frames (arguments, default 21 × 50), after one warm-up block.

#[path = "common/mod.rs"]
mod common;

use std::time::Instant;

fn main() {
    let arg = |i: usize, default: usize| {
        std::env::args()
            .nth(i)
            .map_or(default, |s| s.parse().expect("a count"))
    };
    let (blocks, frames) = (arg(1, 21), arg(2, 50));
    let mut input = common::frame_input();
    let mut block = || {
        let t = Instant::now();
        for _ in 0..frames {
            std::hint::black_box(common::far_field_step(&mut input));
        }
        t.elapsed().as_secs_f64() * 1e6 / frames as f64
    };
    block();
    let mut us: Vec<f64> = (0..blocks.max(1)).map(|_| block()).collect();
    us.sort_by(f64::total_cmp);
    println!("{:.2}", us[us.len() / 2]);
}
