"""``python -m hybrid_vb.bench --only-scaleout``: throughput of ``smooth FOLDER`` (sequences per
second) serially, with ``--jobs 2`` and on a local Ray instance, measured side by side.

The folder holds the first ``--scaleout-sequences`` sequences of the Students intra test part
(noisy boxes, default camera). Each configuration runs the real command line in a fresh
process (``python -m hybrid_vb.smooth FOLDER --out ... --quiet --estimate online``: the
online estimate, as measured before the batch became the default), so the figures include the
interpreter and checkpoint start-up a user pays; ``--ray local`` also includes starting the
Ray instance, and the "Ray, running instance" row connects to one started beforehand
(``--ray auto``, what a cluster user does). Configurations are interleaved over ``repeats``
rounds and the median is reported; the result files of every configuration are compared
with the serial ones (largest difference of any estimate, timings left out).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RAY = str(Path(sys.executable).with_name("ray"))  # the ray CLI of this environment
CONFIGS = {
    "serial": [],
    "--jobs 2": ["--jobs", "2"],
    "--ray local --jobs 2": ["--ray", "local", "--jobs", "2"],
    "Ray, running instance (--ray auto --jobs 2)": ["--ray", "auto", "--jobs", "2"],
}


def _folder(root: Path, n: int) -> Path:
    from .data.render import RenderConfig, render_scene
    from .sequence import save_sequence

    d = root / "seqs"
    d.mkdir()
    seqs = [s for s in render_scene("students", "intra", "test", RenderConfig(condition="noisy"))
            if s.N > 0][:n]
    for i, s in enumerate(seqs):
        save_sequence(s, d / f"students_test_{i:03d}.npz")
    return d


def _max_diff(a: Path, b: Path) -> float:
    worst = 0.0
    for f in sorted(a.glob("*.npz")):
        x, y = np.load(f, allow_pickle=False), np.load(b / f.name, allow_pickle=False)
        for k in x.files:
            if k.startswith("timing_") or x[k].dtype.kind != "f":
                continue
            d = np.abs(x[k] - y[k])
            if np.isfinite(d).any():
                worst = max(worst, float(np.nanmax(d)))
    return worst


def scaleout(n_sequences: int = 48, repeats: int = 3, log=print) -> dict:
    """Median sequences per second per configuration of :data:`CONFIGS` and the largest
    difference of its result files from the serial ones."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        folder = _folder(root, n_sequences)
        frames = sum(int(np.load(f, allow_pickle=False)["boxes"].shape[0])
                     for f in folder.glob("*.npz"))
        ray_started = False
        try:
            if any("auto" in v for v in CONFIGS.values()):
                r = subprocess.run([RAY, "start", "--head", "--num-cpus", "2",
                                    "--include-dashboard", "false", "--disable-usage-stats"],
                                   capture_output=True, text=True, env=env)
                ray_started = r.returncode == 0
                if not ray_started:
                    log(f"ray start failed: {r.stderr.strip()[-300:]}")
            secs: dict[str, list[float]] = {k: [] for k in CONFIGS}
            for rep in range(repeats):
                for name, extra in CONFIGS.items():
                    if "auto" in extra and not ray_started:
                        continue
                    out = root / f"out_{rep}_{list(CONFIGS).index(name)}"
                    cmd = [sys.executable, "-m", "hybrid_vb.smooth", str(folder), "--out",
                           str(out), "--quiet", "--estimate", "online", *extra]
                    t0 = time.perf_counter()
                    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
                    el = time.perf_counter() - t0
                    if r.returncode != 0:
                        raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr[-500:]}")
                    secs[name].append(el)
                    if rep == 0:
                        os.rename(out, root / f"first_{list(CONFIGS).index(name)}")
                    log(f"round {rep + 1}: {name}: {el:.1f} s, {n_sequences / el:.2f} seq/s")
            res = {}
            for i, (name, v) in enumerate(secs.items()):
                if not v:
                    continue
                med = statistics.median(v)
                res[name] = {"seconds": v, "median_s": med, "seq_per_s": n_sequences / med,
                             "max_diff_vs_serial": _max_diff(root / "first_0",
                                                             root / f"first_{i}")}
            base = res["serial"]["seq_per_s"]
            for v in res.values():
                v["speedup"] = v["seq_per_s"] / base
            return {"sequences": n_sequences, "frames": frames, "repeats": repeats,
                    "rows": res}
        finally:
            if ray_started:
                subprocess.run([RAY, "stop", "--force"], capture_output=True, env=env)


def markdown(r: dict) -> str:
    lines = [f"`smooth FOLDER` on {r['sequences']} sequences ({r['frames']} frames, Students "
             f"intra test part, noisy, refine on, `--estimate online`), median of "
             f"{r['repeats']} interleaved rounds, each a fresh process:", "",
             "| backend | seconds (median) | sequences / s | x serial | max diff vs serial |",
             "|---|---:|---:|---:|---:|"]
    for name, v in r["rows"].items():
        lines.append(f"| {name} | {v['median_s']:.1f} | {v['seq_per_s']:.2f} | "
                     f"{v['speedup']:.2f} | {v['max_diff_vs_serial']:.1e} |")
    return "\n".join(lines)
