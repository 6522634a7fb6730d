"""Write an ensemble checkpoint (hybrid_vb/model/ensemble.py): the networks of several
checkpoints of one model config, averaged at test time. The config (mirror averaging
included), calibration and meta are the first checkpoint's (re-run the calibration's drift
fit after: the averaged predictions' variances are not one member's); the meta records the
members and why.

    python scripts/make_ensemble.py A.pt B.pt --out AB.pt --why "val: dt x0.9"
"""

from __future__ import annotations

import argparse

from hybrid_vb.model.checkpoint import load_checkpoint, save_checkpoint
from hybrid_vb.model.ensemble import Ensemble, bare


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--out", required=True)
    p.add_argument("--why", required=True, help="the evidence, stored in the meta")
    a = p.parse_args()
    first, tcfg, calib, meta = load_checkpoint(a.checkpoints[0], plain=True)
    nets = bare(first)
    for path in a.checkpoints[1:]:
        m, t, _, _ = load_checkpoint(path, plain=True)
        if t.model.architecture() != tcfg.model.architecture():  # mirroring: the first's
            raise SystemExit(f"{path}: another model config than {a.checkpoints[0]}'s")
        nets += bare(m)
    meta = dict(meta)
    meta.setdefault("ensemble_log", []).append({"members": list(a.checkpoints), "why": a.why})
    save_checkpoint(a.out, Ensemble(nets), tcfg, calibration=calib, meta=meta)
    print(f"{a.out}: an ensemble of {len(nets)} networks (calibration from "
          f"{a.checkpoints[0]}: re-fit its drift ramp)")


if __name__ == "__main__":
    main()
