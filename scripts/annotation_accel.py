"""How well the ETH/UCY training trajectories fit the smoother's constant-velocity model:
per scene, the rms of each track's second difference (m per step^2), its autocorrelation at
lags 1-3 (0 for the model's white acceleration; -0.67 for white position noise alone) and the
within-frame correlation between tracks.

    python scripts/annotation_accel.py
"""

from __future__ import annotations

import numpy as np

from hybrid_vb.data.eth_ucy import TRAIN_SCENES, load_scene


def main():
    print("| scene | accel rms x / y [m/step^2] | autocorrelation lag 1 / 2 / 3 | "
          "between tracks |\n|---|---|---|---:|")
    for scene in TRAIN_SCENES:
        P = np.asarray(load_scene(scene).positions, dtype=np.float64)  # (F, N, 2)
        a = P[2:] - 2 * P[1:-1] + P[:-2]
        ok = np.isfinite(a).all(-1)
        lags = []
        for d in (1, 2, 3):
            x, y, m = a[d:], a[:-d], ok[d:] & ok[:-d]
            lags.append(np.sum(x[m] * y[m]) / np.sqrt(np.sum(x[m] ** 2) * np.sum(y[m] ** 2)))
        num = den = 0.0
        for f in range(a.shape[0]):
            v = a[f][ok[f]]
            if len(v) >= 2:
                s = v.sum(0)
                num += s @ s - (v * v).sum()
                den += (len(v) - 1) * (v * v).sum()
        rms = np.sqrt((a[ok] ** 2).mean(0))
        print(f"| {scene} | {rms[0]:.3f} / {rms[1]:.3f} | "
              + " / ".join(f"{x:+.2f}" for x in lags) + f" | {num / den:+.3f} |")


if __name__ == "__main__":
    main()
