"""Count the boxes the image's bottom border cut (``smoother.clipped_bottom``) and those of them
``SmootherConfig.clipped_head`` "above" / "nearer" reprojects through the head, with each track's
height as the smoother sees it online (``TrackHeights``), in folders of sequence files or in
val rendered with random cameras (docs/RESULTS.md, "A cut box on a low camera").

    python scripts/cut_box_count.py runs/wheel2057/*/seq
    python scripts/cut_box_count.py --val 16:7 16:8 64:9
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hybrid_vb.sequence import load_sequence  # noqa: E402
from hybrid_vb.smoother import clipped_bottom, head_instead  # noqa: E402
from hybrid_vb.track_heights import TrackHeights  # noqa: E402


def count(seqs) -> tuple[int, int, int, int]:
    """``(cut boxes, "above" ones, "nearer" ones, sequences with an "above" one)``."""
    cut = above = nearer = files = 0
    for s in seqs:
        heights, hit = TrackHeights(s), False
        for t in range(s.T):
            for n in np.flatnonzero(s.observed[t]):
                box = s.boxes[t, n]
                heights.observe(int(n), box)
                if not clipped_bottom(box, s.image_size[1]):
                    continue
                h = heights.half(int(n))
                cut += 1
                a = head_instead("above", box, h, s.camera_height)
                above += a
                nearer += head_instead("nearer", box, h, s.camera_height)
                hit |= a
        files += hit
    return cut, above, nearer, files


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folders", nargs="*", help="folders of sequence .npz files")
    p.add_argument("--val", nargs="*", default=[], metavar="K:SEED",
                   help="val parts of the training scenes with K random cameras of SEED")
    a = p.parse_args()
    rows = [(f, [load_sequence(x) for x in sorted(glob.glob(f"{f}/*.npz"))])
            for f in a.folders]
    if a.val:
        from absmotion_probe import val_sequences

        for spec in a.val:
            k, seed = (int(x) for x in spec.split(":"))
            rows.append((f"val, {k} cameras of seed {seed}", val_sequences(k, seed)[0]))
    print("| files | sequences | cut boxes | head, above | head, nearer | sequences with above |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, seqs in rows:
        print(f"| {name} | {len(seqs)} | " + " | ".join(map(str, count(seqs))) + " |")


if __name__ == "__main__":
    main()
