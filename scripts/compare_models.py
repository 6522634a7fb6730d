"""A new model against a baseline model on a check script's files: per scene and pooled, the
baseline's network alone, the new network alone and the new hybrid without odometry (the
result extra ``no_odometry_*``), with the ratios to the baseline (95 % paired bootstrap over
sequences).

Layout: ROOT/<scene>/seq (inputs), ROOT/<scene>/res (a ``scripts/odometry_check.sh`` run with
the new model), ROOT/<scene>/res_base (``smooth ROOT/<scene>/seq --out ROOT/<scene>/res_base
--refine off --checkpoint BASELINE``).

    python scripts/compare_models.py runs/odometry_wheel_r
"""

import sys
from pathlib import Path

import numpy as np

from hybrid_vb.metrics import error_terms, ratio_interval, summarize
from hybrid_vb.sequence import load_result, load_sequence

SCENES = ("zara1", "zara2", "zara3", "students001", "uni_examples")
ROWS = ("baseline alone", "new alone", "new refine-on, no odometry")


def scene_terms(root: Path, scene: str) -> dict[str, list]:
    t = {k: [] for k in ROWS}
    for sp in sorted((root / scene / "seq").glob("*.npz")):
        seq = load_sequence(sp)
        r = load_result(root / scene / "res" / f"{sp.stem}.result.npz")
        b = load_result(root / scene / "res_base" / f"{sp.stem}.result.npz")
        ex = r.extras
        t["baseline alone"].append(error_terms(seq, b.raw_camera, b.raw_positions, "rollout"))
        t["new alone"].append(error_terms(seq, r.raw_camera, r.raw_positions, "rollout"))
        t["new refine-on, no odometry"].append(error_terms(
            seq, ex["no_odometry_camera"], ex["no_odometry_positions"], "rollout",
            ex["no_odometry_positions_cov"]))
    return t


def row(name: str, t: dict[str, list]) -> str:
    cells = []
    for k in ROWS[1:]:
        m = summarize(t[k])
        rx, rt = (ratio_interval(t[k], t["baseline alone"], key) for key in ("dx", "dt"))
        cells.append(f"{m['dx']:.3f} / {m['dt']:.3f} (x{rx[0]:.3f} [{rx[1]:.3f}, {rx[2]:.3f}]"
                     f" / x{rt[0]:.3f} [{rt[1]:.3f}, {rt[2]:.3f}])")
    b = summarize(t["baseline alone"])
    return (f"| {name} ({len(t['baseline alone'])}) | {b['dx']:.3f} / {b['dt']:.3f} | "
            + " | ".join(cells) + " |")


def main(root: Path) -> None:
    np.seterr(all="ignore")
    print("| scene (sequences) | baseline alone dx / dt | new alone dx / dt (vs baseline) | "
          "new refine-on, no odometry (vs baseline) |")
    print("|---|---|---|---|")
    pooled = {k: [] for k in ROWS}
    for s in SCENES:
        t = scene_terms(root, s)
        print(row(s, t))
        for k in ROWS:
            pooled[k] += t[k]
    print(row("pooled", pooled))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
