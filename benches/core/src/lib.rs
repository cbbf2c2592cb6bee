//! Benchmarks only: see `benches/kalman_frame_*.rs`.
