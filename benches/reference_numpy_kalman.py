#!/usr/bin/env python3
"""The authors' far-field Kalman update (KalmanBeliefUpdater.update_state_from_observations,
fitam-reference-code.md §5.3) in numpy, on the same scenario as benches/kalman_frame_*:
a 1000 × 1000 grid, a frozen 25 m local disk, one frame of 32 slices × 3 bins, then process
noise on every unfrozen cell. Swath indices are precomputed (the reference's swath library), so
only the update itself is timed. Prints the median over repeated frames, in milliseconds.

    python3 -m venv /tmp/np && /tmp/np/bin/pip install numpy && /tmp/np/bin/python benches/reference_numpy_kalman.py
"""
import time

import numpy as np

N, Q, P0 = 1000, 0.001, 0.4
rng = np.random.default_rng(0)
x = np.full((N, N), 1.0, dtype=np.float32)
p = np.full((N, N), P0, dtype=np.float32)
gt = np.zeros((N, N), dtype=bool)
ci, cj = 502, 503  # robot cell (row, column)
ii, jj = np.mgrid[0:N, 0:N]
di, dj = ii - ci, jj - cj
r = np.sqrt(di**2 + dj**2)
yaw = np.mod(np.arctan2(-di, dj), 2 * np.pi)
disk = r <= 25
x[disk], p[disk], gt[disk] = 0.5, 0.0, True

edges = [25, 50, 75, 100]
b = 2 * np.pi / 32
left0 = 0.7
slices = []
for k in range(32):
    left = np.mod(left0 - k * b, 2 * np.pi)
    right = np.mod(left - b, 2 * np.pi)
    in_wedge = (yaw >= right) & (yaw <= left) if right < left else (yaw >= right) | (yaw <= left)
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = in_wedge & (r >= lo) & (r <= hi)
        bins.append(np.nonzero(m))
    slices.append(bins)
meas = [[(rng.uniform(0.2, 2.0), rng.uniform(0.05, 0.6)) for _ in range(3)] for _ in range(32)]


def frame():
    for k in range(32):
        idx_i = np.concatenate([s[0] for s in slices[k]])
        idx_j = np.concatenate([s[1] for s in slices[k]])
        z = np.concatenate([np.full(len(s[0]), meas[k][n][0], np.float32) for n, s in enumerate(slices[k])])
        rr = np.concatenate([np.full(len(s[0]), meas[k][n][1], np.float32) for n, s in enumerate(slices[k])])
        pp = p[idx_i, idx_j]
        kk = np.where(pp == 0, 0.0, pp / (pp + rr))
        xx = x[idx_i, idx_j]
        inf = np.isinf(xx)
        xx = np.where(inf, 0.0, xx)
        xx = xx + kk * (z - xx)
        xx[inf] = np.inf
        if np.isnan(xx).any() or (xx < 0).any():
            raise RuntimeError("NaN or negative mean")
        x[idx_i, idx_j] = xx
        p[idx_i, idx_j] = (1 - kk) * pp
    p[~gt] += Q


def median_ms(frames=40):
    """Median wall time of one frame, in milliseconds, over `frames` frames."""
    times = []
    for _ in range(frames):
        t = time.perf_counter()
        frame()
        times.append(time.perf_counter() - t)
    return float(np.median(times)) * 1e3, min(times) * 1e3


if __name__ == "__main__":
    med, low = median_ms()
    print(f"numpy reference frame: median {med:.2f} ms (min {low:.2f}) over 40 frames")
