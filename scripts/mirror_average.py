"""Switch a checkpoint's test-time mirror averaging on or off (``ModelConfig.mirror_average``,
hybrid_vb/model/mirror.py) and record why in its meta. The smoother's calibration was fitted on
one of the two: re-run ``python -m hybrid_vb.calibration`` after switching.

    python scripts/mirror_average.py runs/vb_r_mirror.pt on --why "val: dt x0.90"
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from hybrid_vb.model.checkpoint import load_checkpoint, save_checkpoint


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("state", choices=("on", "off"))
    p.add_argument("--why", required=True, help="the evidence, stored in the meta")
    a = p.parse_args()
    model, tcfg, calib, meta = load_checkpoint(a.checkpoint, plain=True)
    on = a.state == "on"
    tcfg = replace(tcfg, model=replace(tcfg.model, mirror_average=on))
    meta = dict(meta)
    meta.setdefault("mirror_average_log", []).append({"mirror_average": on, "why": a.why})
    save_checkpoint(a.checkpoint, model, tcfg, calibration=calib, meta=meta)
    print(f"{a.checkpoint}: mirror_average {on} (the calibration was fitted before: re-run "
          "python -m hybrid_vb.calibration)")


if __name__ == "__main__":
    main()
