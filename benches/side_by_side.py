#!/usr/bin/env python3
"""The far-field frame in Rust against the authors' numpy update, side by side: ROUNDS rounds,
each timing our frame (median of 21 blocks of 50 frames, `benches/frame_timer.rs`) and then
the numpy frame (median of 15, `benches/reference_numpy_kalman.py`) right after it, about
0.1 s apart, so both see the same load (the shared VM switches between a fast and a slow
state every few seconds). Prints each round's pair and ratio, and the median ratio.

    cargo build --release -p fitam-core-benches --example frame_timer
    python3 benches/side_by_side.py [ROUNDS] [path to frame_timer]
"""
import os
import statistics
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference_numpy_kalman as reference  # noqa: E402

rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 25
target = os.environ.get("CARGO_TARGET_DIR", "target")
timer = sys.argv[2] if len(sys.argv) > 2 else os.path.join(target, "release", "examples", "frame_timer")
ratios = []
for i in range(rounds):
    ours_us = float(subprocess.run([timer], check=True, capture_output=True, text=True).stdout)
    numpy_ms, _ = reference.median_ms(15)
    ratios.append(numpy_ms * 1e3 / ours_us)
    print(f"round {i + 1}: ours {ours_us:.1f} µs, numpy {numpy_ms:.2f} ms: {ratios[-1]:.0f}×")
print(f"median ratio {statistics.median(ratios):.0f}× (range {min(ratios):.0f}–{max(ratios):.0f}×) over {rounds} rounds")
