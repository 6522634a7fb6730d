"""Markdown table of checkpoints: what each is, its training time, steps, chosen validation
step and calibration. Run: python scripts/checkpoint_table.py [CKPT.pt or FOLDER ...] (default:
the shipped ones, hybrid_vb/checkpoints/)."""

import hashlib
import sys
from pathlib import Path

import torch

CK = Path(__file__).resolve().parents[1] / "hybrid_vb" / "checkpoints"
given = [Path(a) for a in sys.argv[1:]] or [CK]
paths = [q for g in given for q in (sorted(g.glob("*.pt")) if g.is_dir() else [g])]
for q in paths:
    if not q.is_file():
        sys.exit(f"error: {q}: no such file")
print("| checkpoint | model | trained on | steps (best val step) | train minutes | smoother "
      "calibration | sha256 (first 12) |")
print("|---|---|---|---:|---:|---|---|")
for p in paths:
    b = torch.load(p, map_location="cpu", weights_only=True)
    c, m, cal = b["config"], b["meta"], b.get("calibration", {})
    mc = c["model"]
    kind = mc["kind"]
    if kind == "viewbirdiformer":
        if not mc["rel_transform"]:
            kind += " w/o RelTransform"
        elif not c["reproj_loss"]:
            kind += " w/o ReprojectionLoss"
    if c.get("bptt_frames"):
        kind += (f", fine-tuned on its own rollouts (--bptt {c['bptt_frames']}, "
                 f"from {Path(c['init']).name}, {c['cameras']} random cameras)")
    if mc.get("mirror_average"):
        kind += "; mirror-averaged at inference"
    sm = cal.get("smoother")
    ego = sm and "(" + ",".join(f"{x:.1f}" for x in (sm["ego_scale"] if isinstance(
        sm["ego_scale"], (list, tuple)) else [sm["ego_scale"]] * 3)) + ")"
    calib = "—" if not sm else (f"px {sm['pixel_sigma']:.2f}, accel {sm['accel_sigma']:.3f}, "
                                f"scales ego {ego} rel {sm['rel_scale']:.1f} vel "
                                f"{sm['vel_scale']:.1f}, drift "
                                + ("—" if not sm.get("drift_sigma") else
                                   f"x{sm['drift_sigma']:.3f} summed network std"
                                   if sm.get("drift_mode") == "network" else
                                   f"{sm['drift_sigma']:.3f} m/step"))
    if sm and sm.get("cam_accel_sigma"):
        calib += ", camera prior (" + ",".join(f"{x:.3f}" for x in sm["cam_accel_sigma"]) + ")"
    if sm and sm.get("unseen_scale", 1.0) != 1.0:
        calib += f", out-of-view priors x{sm['unseen_scale']:g}"
    if sm and (sm.get("rel_corr") or sm.get("vel_corr")):
        calib += f", corr rel {sm.get('rel_corr', 0):.2f} vel {sm.get('vel_corr', 0):.2f}"
    if sm:
        calib += f", feedback {sm.get('feedback', 'refined')}"
    if cal.get("smoother_one_step"):
        calib += f"; one-step: cov x{cal['smoother_one_step'].get('cov_scale', 1.0):.2f}"
    sha = hashlib.sha256(p.read_bytes()).hexdigest()[:12]
    subset = (f", a subset: {m['train_sequences']} sequences (--max-sequences)"
              if m.get("subset") else "")
    print(f"| `{p.name}` | {kind} | {c['scene']} / {c['split']} / {c['condition']}{subset} | "
          f"{m.get('steps', '?')} ({m.get('step', '?')}) | {m.get('train_minutes', 0):.1f} | "
          f"{calib} | `{sha}` |")
