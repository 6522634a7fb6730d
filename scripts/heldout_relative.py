"""Held-out (or any) result folders scored relative to each frame's camera: for the tracks seen
at the frame, the error of ``rel_positions`` (``T_gt^-1 p_gt`` the truth, camera ground frame)
and the share inside the 95 % ellipse of ``rel_positions_cov``, per scene and pooled, for one
or more result folders of the same files (e.g. a change and the run before it); the last
column is the network alone of the first folder (its ``raw_camera`` / ``raw_positions``); rms
and in95 also by the true distance from the camera (0-4, 4-8, 8+ m). A
second table: the tracks out of view at the frame (no box, still estimated), error and in95.
``--undo M PX`` adds the first folder with the seen tracks' covariance read-out
(``rel_seen_scale``, ``rel_range_px``) taken off again, and a third table: its world positions'
in95 with and without the term.

    python scripts/heldout_relative.py runs/batch_check/all runs/batch_check/res_online \
        runs/batch_check/res_online_prev
"""

from __future__ import annotations

import argparse
import glob
import os

import numpy as np

from hybrid_vb import geometry as geo
from hybrid_vb.calibration.noise import CHI2_95
from hybrid_vb.metrics import error_terms, summarize
from hybrid_vb.sequence import load_result, load_sequence
from hybrid_vb.smoother_solve import range_variance

SCENES = ("zara1", "zara2", "zara3", "students001", "uni_examples")
BANDS = ((0.0, 4.0), (4.0, 8.0), (8.0, np.inf))


def world_without(world, seq, res, s_, add, scene, with_name, without_name):
    """--undo's world table: the folder's world positions' error terms as written
    (``with_name``) and with the range term ``add`` (camera axes, of the seen entries ``s_``)
    rotated into world axes and taken off (``without_name``)."""
    W = res.positions_cov.copy()
    yaw = np.broadcast_to(res.camera[:, None, 2], s_.shape)[s_]
    c, sn = np.cos(yaw), np.sin(yaw)
    Rw = np.stack([np.stack([c, -sn], -1), np.stack([sn, c], -1)], -2)
    W[s_] = W[s_] - Rw @ add @ np.swapaxes(Rw, -1, -2)
    for w_r, cov in ((with_name, res.positions_cov), (without_name, W)):
        t_ = error_terms(seq, res.camera, res.positions, res.protocol, cov)
        for k in (scene, "pooled"):
            world.setdefault(w_r, {}).setdefault(k, []).append(t_)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sequences")
    p.add_argument("results", nargs="+")
    p.add_argument("--undo", nargs=2, type=float, metavar=("M", "PX"), default=None,
                   help="also score the first folder with SmootherConfig.rel_seen_scale = M "
                   "and rel_range_px = PX taken off its seen tracks' covariances (exactly: "
                   "minus the range term of the written rel_positions, over M): the same run "
                   "as the code without them")
    p.add_argument("--relative-only", action="store_true",
                   help="with --undo: the first folder's run had rel_range_world = False (the "
                   "term in the relative covariances only, the world ones the graph's): no "
                   "world table")
    p.add_argument("--undo-unseen", type=float, metavar="K", default=None,
                   help="also score the first folder with SmootherConfig.rel_unseen_scale = K "
                   "taken off its tracks out of view (their relative covariances over K)")
    a = p.parse_args()
    if a.relative_only and not a.undo:
        p.error("--relative-only goes with --undo")
    if a.undo_unseen is not None and not (np.isfinite(a.undo_unseen) and a.undo_unseen > 0):
        p.error(f"--undo-unseen: K must be > 0, got {a.undo_unseen}")
    src = {r: r for r in a.results}
    if a.undo or a.undo_unseen:
        parts = ([f"{a.undo[0]:g} x, {a.undo[1]:g} px"] if a.undo else []) + (
            [f"out of view {a.undo_unseen:g} x"] if a.undo_unseen else [])
        undone = f"{a.results[0]} without ({'; '.join(parts)})"
        src[undone] = a.results[0]
        a.results = a.results + [undone]
    rows: dict[str, dict[str, list]] = {r: {} for r in a.results + ["network alone"]}
    unseen: dict[str, dict[str, list]] = {r: {} for r in a.results}  # tracks out of view
    world: dict[str, dict[str, list]] = {}  # --undo: world positions' terms, with / without
    for f in sorted(glob.glob(os.path.join(a.sequences, "*.npz"))):
        name = os.path.basename(f)
        seq = load_sequence(f)
        true = geo.transform_to(seq.gt_camera[:, None, :], seq.gt_positions)
        dist = np.linalg.norm(true, axis=-1)
        scene = next((s for s in SCENES if name.startswith(s + "_")), "other")
        for r in a.results:
            res = load_result(os.path.join(src[r], name[:-len(".npz")] + ".result.npz"))
            rel, C = res.extras.get("rel_positions"), res.extras.get("rel_positions_cov")
            if rel is None or C is None:
                raise SystemExit(f"{r}: {name}: no rel_positions (an online refine-on result?)")
            if src[r] != r and a.undo:  # --undo
                C = C.copy()
                s_ = seq.observed & np.isfinite(C[..., 0, 0])
                add = range_variance(rel[s_], seq.intrinsics[1, 1], seq.camera_height,
                                     a.undo[1])
                C[s_] = (C[s_] - add) / a.undo[0]
                if not a.relative_only:
                    world_without(world, seq, res, s_, add, scene, src[r], r)
            if src[r] != r and a.undo_unseen:  # --undo-unseen
                C = C.copy()
                C[~seq.observed] = C[~seq.observed] / a.undo_unseen
            ok = seq.observed & np.isfinite(true[..., 0]) & np.isfinite(C[..., 0, 0])
            e = rel[ok] - true[ok]
            q = np.einsum("ki,kij,kj->k", e, np.linalg.inv(C[ok]), e)
            block = np.c_[np.linalg.norm(e, axis=-1), q <= CHI2_95[2], dist[ok]]
            for k in (scene, "pooled"):
                rows[r].setdefault(k, []).append(block)
            out = ~seq.observed & np.isfinite(true[..., 0]) & np.isfinite(C[..., 0, 0])
            eo = rel[out] - true[out]
            qo = np.einsum("ki,kij,kj->k", eo, np.linalg.inv(C[out]), eo)
            for k in (scene, "pooled"):
                unseen[r].setdefault(k, []).append(np.c_[np.linalg.norm(eo, axis=-1),
                                                         qo <= CHI2_95[2]])
            if r == a.results[0]:  # the same tracks, the network's own estimate
                net = geo.transform_to(res.raw_camera[:, None, :], res.raw_positions)[ok]
                nb = np.c_[np.linalg.norm(net - true[ok], axis=-1), np.zeros(len(e)), dist[ok]]
                for k in (scene, "pooled"):
                    rows["network alone"].setdefault(k, []).append(nb)
    cols = a.results + ["network alone"]
    print("| scene | " + " | ".join(f"{r}: rms / median [m], in95; rms 0-4 / 4-8 / 8+ m"
                                    + ("" if r == "network alone" else
                                       "; in95 0-4 / 4-8 / 8+ m") for r in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for k in [s for s in SCENES if s in rows[a.results[0]]] + ["pooled"]:
        cells = []
        for r in cols:
            x = np.concatenate(rows[r][k])
            bands = [np.sqrt((x[(x[:, 2] >= lo) & (x[:, 2] < hi), 0] ** 2).mean())
                     for lo, hi in BANDS]
            in95 = f"{x[:, 1].mean():.3f}" if r != "network alone" else "-"
            cells.append(f"{np.sqrt((x[:, 0] ** 2).mean()):.3f} / {np.median(x[:, 0]):.3f}, "
                         f"{in95}; " + " / ".join(f"{b:.3f}" for b in bands))
            if r != "network alone":
                cells[-1] += "; " + " / ".join(
                    f"{x[(x[:, 2] >= lo) & (x[:, 2] < hi), 1].mean():.3f}" for lo, hi in BANDS)
        print(f"| {k} ({len(rows[a.results[0]][k])}) | " + " | ".join(cells) + " |")
    print("\ntracks out of view at the frame (only predicted, still estimated):")
    print("| scene | " + " | ".join(f"{r}: entries, rms / median [m], in95" for r in a.results)
          + " |")
    print("|---|" + "---|" * len(a.results))
    for k in [s for s in SCENES if s in unseen[a.results[0]]] + ["pooled"]:
        cells = []
        for r in a.results:
            x = np.concatenate(unseen[r][k])
            cells.append(f"{len(x)}, {np.sqrt((x[:, 0] ** 2).mean()):.3f} / "
                         f"{np.median(x[:, 0]):.3f}, {x[:, 1].mean():.3f}" if len(x) else "-")
        print(f"| {k} | " + " | ".join(cells) + " |")
    if world:
        print("\nworld positions in95 (as `python -m hybrid_vb.score`), with / without:")
        print("| scene | " + " | ".join(world) + " |")
        print("|---|" + "---|" * len(world))
        for k in [s for s in SCENES if s in rows[a.results[0]]] + ["pooled"]:
            print(f"| {k} | " + " | ".join(f"{summarize(world[w][k])['in95']:.3f}"
                                           for w in world) + " |")


if __name__ == "__main__":
    main()
