#!/usr/bin/env python3
"""Our D* Lite against the authors' C++ D* Lite on the authors' planner workload, side by side
in one run (`benches/dstar_peer_workload.rs` describes the workload and the timed spans).

The peer is `dstar-lite` (github efahnestock/dstar-lite-python, the pybind11 port of
ArekSredzki/dstar-lite that the authors' `dstar_lite_interface.py` imports), built here from a
checkout with pip's default flags (`-O3 -DNDEBUG`, from the interpreter's CFLAGS) and driven
through its Python binding, as the authors drive it; its time is the C++ calls' wall time.
Optionally the same harness built from an older git ref of this repository ("ours before").

Each round runs ours before (if asked), ours, and the peer, REPS repetitions each, one right
after the other, so all see the same load; the table gives medians over all repetitions.

The peer's cost model differs from ours in units only: it requires every cell cost >= 1 and
uses the octile distance in cells as its heuristic, so it gets the map scaled as the authors'
wrapper scales it, by 1 / (0.2 - 1e-6) (infinity stays infinity), with row i = y, column
j = x. Its edges are ours (the destination cell's cost, x sqrt(2) diagonally, 8-connected,
corner cutting allowed), so the shortest paths are the same and its costs are ours x the
scale. Paths are compared cell by cell, and costs as each implementation's path summed on
our (unscaled) map.

    python3 benches/dstar_side_by_side.py PEER_CHECKOUT [--before-ref REF] [--rounds 5] [--reps 3]

Needs numpy and pybind11 (plus setuptools and wheel) in the running interpreter, and cargo.
"""
import argparse
import contextlib
import json
import math
import os
import platform
import shutil
import statistics
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
EXAMPLE = "dstar_peer_workload"
PEER_SCALE = 1.0 / (0.2 - 1e-6)  # the authors' map scaling (reference §8)


def build_ours(root, target):
    env = dict(os.environ, CARGO_TARGET_DIR=target)
    subprocess.run(
        ["cargo", "build", "--release", "-q", "-p", "fitam-sim", "--example", EXAMPLE],
        cwd=root, env=env, check=True,
    )
    return os.path.join(target, "release", "examples", EXAMPLE)


def build_before(ref, work):
    """Our harness built against the planner at git `ref` (a copy in `work`, own target dir)."""
    src = os.path.join(work, "src")
    if os.path.exists(src):
        shutil.rmtree(src)
    os.makedirs(src)
    archive = subprocess.run(["git", "archive", ref], cwd=ROOT, check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", src], input=archive.stdout, check=True)
    shutil.copy(os.path.join(HERE, EXAMPLE + ".rs"), os.path.join(src, "benches", EXAMPLE + ".rs"))
    manifest = os.path.join(src, "fitam-sim", "Cargo.toml")
    with open(manifest) as f:
        text = f.read()
    if EXAMPLE not in text:
        # The harness reads the thread's CPU clock through libc (a workspace dependency).
        if "[dev-dependencies]" in text:
            text = text.replace("[dev-dependencies]", "[dev-dependencies]\nlibc = { workspace = true }", 1)
        else:
            text += "\n[dev-dependencies]\nlibc = { workspace = true }\n"
        text += f'\n[[example]]\nname = "{EXAMPLE}"\npath = "../benches/{EXAMPLE}.rs"\n'
        with open(manifest, "w") as f:
            f.write(text)
    return build_ours(src, os.path.join(work, "target"))


def build_peer(checkout, work):
    dest = os.path.join(work, "peer")
    if os.path.exists(dest):
        shutil.rmtree(dest)
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", dest]
    try:
        import pybind11  # noqa: F401
        cmd.append("--no-build-isolation")
    except ImportError:
        pass
    subprocess.run(cmd + [checkout], check=True)
    sys.path.insert(0, dest)
    import dstar_lite
    return dstar_lite


def read_workload(path):
    with open(path, "rb") as f:
        data = f.read()
    assert data[:8] == b"FITAMDSW", "not a workload file"
    version, w, h, res, min_cost, sx, sy, gx, gy = struct.unpack_from("<3I2f4i", data, 8)
    assert version == 1
    at = 8 + struct.calcsize("<3I2f4i")
    costs = np.frombuffer(data, "<f4", w * h, at).reshape(h, w)
    at += 4 * w * h
    (n_cycles,) = struct.unpack_from("<I", data, at)
    at += 4
    cycles = []
    for _ in range(n_cycles):
        cx, cy, n = struct.unpack_from("<2iI", data, at)
        at += 12
        rec = np.frombuffer(data, np.dtype([("x", "<i4"), ("y", "<i4"), ("c", "<f4")]), n, at)
        at += 12 * n
        cycles.append(((int(cx), int(cy)), rec))
    return dict(w=w, h=h, res=res, min_cost=min_cost, start=(sx, sy), goal=(gx, gy),
                costs=costs, cycles=cycles)


@contextlib.contextmanager
def quiet_stdout():
    """The peer printf()s a line per replan; keep it out of the table."""
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


def clocks():
    return time.perf_counter(), time.thread_time()


def since(t):
    """(wall ms, thread-CPU ms) since `clocks()` gave `t`."""
    return (time.perf_counter() - t[0]) * 1e3, (time.thread_time() - t[1]) * 1e3


def run_peer(dstar_lite, wl, reps):
    """REPS repetitions of the workload on the peer, in the schema of our harness's lines."""
    scaled = wl["costs"].astype(np.float64) * PEER_SCALE  # inf stays inf
    cycles = []
    for (sx, sy), rec in wl["cycles"]:
        idx = np.ascontiguousarray(np.stack([rec["y"], rec["x"]], axis=1).astype(np.intc))
        val = np.ascontiguousarray(rec["c"].astype(np.float64) * PEER_SCALE)
        cycles.append(((sx, sy), idx, val))
    (sx, sy), (gx, gy) = wl["start"], wl["goal"]
    out = []
    for rep in range(reps):
        paths = []
        cyc = []
        with quiet_stdout():
            t = clocks()
            d = dstar_lite.Dstar(scaled, 10**12, True)
            d.init(sy, sx, gy, gx)
            ok = d.replan()
            path = d.getPath()
            first_ms, first_cpu_ms = since(t)
            assert ok, "peer found no path"
            paths.append(path)
            for (cx, cy), idx, val in cycles:
                t = clocks()
                d.updateStart(cy, cx)
                d.updateCells(idx, val)
                update_ms, update_cpu_ms = since(t)
                t = clocks()
                ok = d.replan()
                path = d.getPath()
                replan_ms, replan_cpu_ms = since(t)
                assert ok, "peer found no path"
                paths.append(path)
                cyc.append(dict(update_ms=update_ms, replan_ms=replan_ms,
                                update_cpu_ms=update_cpu_ms, replan_cpu_ms=replan_cpu_ms))
        line = dict(first_ms=first_ms, first_cpu_ms=first_cpu_ms, cycles=cyc)
        if rep == 0:
            line["paths"] = [dict(cells=[[j, i] for i, j in p]) for p in paths]
        out.append(line)
        del d
    return out


def run_ours(binary, workload, reps):
    res = subprocess.run([binary, "time", workload, str(reps)], check=True,
                         capture_output=True, text=True)
    return [json.loads(line) for line in res.stdout.splitlines()]


def path_costs(wl):
    """Each plan's map (the initial map, then after each cycle's changes), for path costs."""
    costs = wl["costs"].astype(np.float64)
    maps = [costs.copy()]
    for _, rec in wl["cycles"]:
        costs[rec["y"], rec["x"]] = rec["c"].astype(np.float64)
        maps.append(costs.copy())
    return maps


def summed_cost(cost_map, cells, res):
    """Our `CostGrid::path_cost`: every cell after the first pays cost x step length."""
    total = 0.0
    for (x0, y0), (x1, y1) in zip(cells, cells[1:]):
        assert max(abs(x1 - x0), abs(y1 - y0)) == 1, "not an 8-neighbour step"
        step = res * (math.sqrt(2) if x1 != x0 and y1 != y0 else 1.0)
        total += float(cost_map[y1, x1]) * step
    return total


def compare(name, ref, other, maps, res):
    """Path identity and cost agreement of `other` against `ref` (first repetition's paths)."""
    worst = 0.0
    same = 0
    for k, (p, q) in enumerate(zip(ref["paths"], other["paths"])):
        a = summed_cost(maps[k], p["cells"], res)
        b = summed_cost(maps[k], q["cells"], res)
        rel = abs(a - b) / a
        worst = max(worst, rel)
        if p["cells"] == q["cells"]:
            same += 1
        else:
            diverge = next(i for i, (u, v) in enumerate(zip(p["cells"], q["cells"])) if u != v)
            print(f"  {name}: plan {k} differs from cell {diverge} on "
                  f"(costs {a:.9f} vs {b:.9f}, relative {rel:.1e})")
    n = len(ref["paths"])
    print(f"  {name}: {same}/{n} paths identical cell for cell; "
          f"largest relative path-cost difference {worst:.1e}")
    return same == n


def medians(lines, cpu=False):
    """Medians over repetitions: the first plan, and the mean cycle of each repetition."""
    sfx = "_cpu_ms" if cpu else "_ms"
    first = [l["first" + sfx] for l in lines]
    per = lambda key: [statistics.mean(c[key + sfx] for c in l["cycles"]) for l in lines]
    upd, rep = per("update"), per("replan")
    tot = [u + r for u, r in zip(upd, rep)]
    return dict(first=statistics.median(first), cycle=statistics.median(tot),
                update=statistics.median(upd), replan=statistics.median(rep))


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            text = f.read()
        name = next(l.split(":", 1)[1].strip() for l in text.splitlines() if l.startswith("model name"))
        return name, ("avx512f" in text), ("avx2" in text)
    except (OSError, StopIteration):
        return platform.processor() or "unknown", False, False


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("peer", help="a checkout of efahnestock/dstar-lite-python")
    ap.add_argument("--before-ref", help="also time our harness built at this git ref (fd44a04: the planner before its rewrite)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "fitam-dstar-side-by-side"))
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))

    print("building ours ...", flush=True)
    ours = build_ours(ROOT, target)
    before = None
    if args.before_ref:
        print(f"building ours at {args.before_ref} ...", flush=True)
        before = build_before(args.before_ref, args.work)
    print("building the peer ...", flush=True)
    dstar_lite = build_peer(args.peer, args.work)

    workload = os.path.join(args.work, "workload.bin")
    subprocess.run([ours, "export", workload], check=True)
    wl = read_workload(workload)

    runs = {"before": [], "ours": [], "peer": []}
    first_lines = {}
    for r in range(args.rounds):
        # One extra repetition per round and implementation, dropped: a process's (or, for
        # the peer, a fresh planner's) first touch of its memory pays page faults that later
        # repetitions, reusing freed memory, do not (large in a VM).
        got = {}
        if before:
            got["before"] = run_ours(before, workload, args.reps + 1)
        got["ours"] = run_ours(ours, workload, args.reps + 1)
        got["peer"] = run_peer(dstar_lite, wl, args.reps + 1)
        for k, v in got.items():
            first_lines.setdefault(k, v[0])
            runs[k] += v[1:]
        m = {k: medians(v[-args.reps:]) for k, v in runs.items() if v}
        print(f"round {r + 1}: " + "; ".join(
            f"{k} first {v['first']:.1f} ms, cycle {v['cycle']:.2f} ms" for k, v in m.items()),
            flush=True)

    maps = path_costs(wl)
    print("\nidentity (first repetition's paths, against ours):")
    ok = compare("peer", first_lines["ours"], first_lines["peer"], maps, wl["res"])
    if before:
        ok &= compare("ours before", first_lines["ours"], first_lines["before"], maps, wl["res"])
    exp = first_lines["ours"]
    print(f"  ours: first plan {exp['first_expansions']} expansions; cycles "
          + ", ".join(f"{c['changed']} cells / {c['expansions']} expansions" for c in exp["cycles"]))

    name, avx512, avx2 = cpu_name()
    n = args.rounds * args.reps
    print(f"\n{name} ({'AVX-512' if avx512 else 'AVX2' if avx2 else 'no AVX2'}), {os.cpu_count()} CPUs, "
          f"single-threaded, medians of {n} repetitions in {args.rounds} interleaved rounds, ms "
          f"(load average {os.getloadavg()[0]:.1f} at the end)")
    rows = [("first plan", "first"), ("per cycle", "cycle"),
            ("  cell updates", "update"), ("  replan", "replan")]
    cols = [k for k in ("before", "ours", "peer") if runs[k]]
    for cpu in (False, True):
        m = {k: medians(runs[k], cpu) for k in cols}
        print("\nthread CPU time" if cpu else "\nwall time")
        head = "".join(f"{c:>10}" for c in cols) + f"{'peer/ours':>11}"
        if before:
            head += f"{'before/ours':>13}"
        print(f"{'':16}{head}")
        for label, key in rows:
            line = f"{label:16}" + "".join(f"{m[c][key]:10.2f}" for c in cols)
            line += f"{m['peer'][key] / m['ours'][key]:10.1f}×"
            if before:
                line += f"{m['before'][key] / m['ours'][key]:12.1f}×"
            print(line)
    if not ok:
        sys.exit("paths differ (see above)")


if __name__ == "__main__":
    main()
