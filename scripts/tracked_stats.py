"""What the `tracked` condition does to identities (rendering only, no network): per scene part,
sequences, frames, boxes per frame, the share of false-positive boxes, track ids per true person
(fragmentation) and ID switches, from each file's ``gt_identity``
(:func:`hybrid_vb.data.tracker.identity_stats`; persons counted per sequence).

    python scripts/tracked_stats.py [--part val] [--video-factor 10]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from hybrid_vb.data.eth_ucy import TRAIN_SCENES
from hybrid_vb.data.render import RenderConfig, render_scene
from hybrid_vb.data.tracker import identity_stats


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--part", default="val")
    p.add_argument("--scenes", nargs="+", default=list(TRAIN_SCENES))
    p.add_argument("--video-factor", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    cfg = RenderConfig(condition="tracked")
    if a.video_factor is not None:
        cfg = replace(cfg, video_factor=a.video_factor)
    print("| scene | sequences | frames | boxes / frame | false-positive share | track ids / "
          "person | ID switches |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for scene in a.scenes:
        n = frames = 0
        tot = {"entries": 0, "false_positives": 0, "persons": 0, "person_tracks": 0,
               "id_switches": 0}
        for seq in render_scene(scene, "intra", a.part, cfg, seed=a.seed):
            n += 1
            frames += seq.T
            st = identity_stats(seq.extras["gt_identity"])
            for k in tot:
                tot[k] += st[k]
        print(f"| {scene} | {n} | {frames} | {tot['entries'] / max(frames, 1):.2f} | "
              f"{tot['false_positives'] / max(tot['entries'], 1):.3f} | "
              f"{tot['person_tracks'] / max(tot['persons'], 1):.2f} | {tot['id_switches']} |")


if __name__ == "__main__":
    main()
