"""Training under torchrun: two gloo processes (DistributedDataParallel, CPU) log the global
losses of the single-process run with the same seed, and rank 0 alone writes one checkpoint
that loads with the single-process keys."""

import json
import os
import subprocess
import sys

import numpy as np
import torch
import torch.distributed

from hybrid_vb.model import load_checkpoint

STEPS = 4
ARGS = ["--scene", "hotel", "--split", "intra", "--steps", str(STEPS), "--batch", "32",
        "--eval-every", "1000", "--max-sequences", "12", "--quiet"]
# launcher variables of an enclosing run must not leak into the children
LAUNCH_VARS = ("WORLD_SIZE", "RANK", "LOCAL_RANK", "LOCAL_WORLD_SIZE", "GROUP_RANK",
               "MASTER_ADDR", "MASTER_PORT", "TORCHELASTIC_RUN_ID")


def _train(launcher: list, tmp_path, name: str):
    """Run the CLI in a child process; (checkpoint path, loss-log records, out folder)."""
    folder = tmp_path / name
    folder.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in LAUNCH_VARS}
    env["OMP_NUM_THREADS"] = "1"
    cmd = launcher + ARGS + ["--out", str(folder / "m.pt"), "--loss-log",
                             str(folder / "loss.jsonl")]
    # each run takes ~3-5 s here; the timeouts keep the whole test under 90 s even if a
    # rank hangs
    r = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, timeout=40)
    assert r.returncode == 0, f"{' '.join(cmd)} failed:\n{r.stderr[-3000:]}"
    recs = [json.loads(line) for line in (folder / "loss.jsonl").read_text().splitlines()]
    return folder / "m.pt", recs, folder


def test_two_processes_reproduce_the_single_process_losses(tmp_path):
    # CI has torch.distributed with gloo: their absence is a failure, not a skip
    assert torch.distributed.is_available() and torch.distributed.is_gloo_available()
    one_pt, one, _ = _train([sys.executable, "-m", "hybrid_vb.train"], tmp_path, "one")
    ddp_pt, ddp, folder = _train([sys.executable, "-m", "torch.distributed.run", "--standalone",
                                  "--nproc_per_node", "2", "-m", "hybrid_vb.train"],
                                 tmp_path, "ddp")

    # rank 0 alone writes: one line per step, one checkpoint, no temporary files left
    assert [r["step"] for r in ddp] == list(range(1, STEPS + 1)) == [r["step"] for r in one]
    assert sorted(p.name for p in folder.iterdir()) == ["loss.jsonl", "m.pt"]

    # Same global batch and perturbations; each masked mean is a rank's partial sum over the
    # all-reduced global count, so the logged global terms differ from one process only by
    # float32 rounding (summation order, the count-ratio factor). Measured here: <= 1e-7
    # relative, <= 3e-8 absolute on every term (10-step runs with scheduled sampling:
    # <= 1.1e-6 relative, <= 1e-6 absolute); "total" is a near-cancelling sum of terms ~0.5
    # (1.1e-5 relative at step 4), hence the absolute tolerance. Per-rank means without the
    # global counts are off by 1e-3..1e-1. Steps 2.. also check that DDP's averaged
    # gradients are the global batch's gradient.
    for a, b in zip(ddp, one):
        for k in b:
            np.testing.assert_allclose(a[k], b[k], rtol=1e-5, atol=1e-6,
                                       err_msg=f"step {b['step']} loss {k}")
    worst = max(abs(a[k] - b[k]) / max(abs(b[k]), 1e-12) for a, b in zip(ddp, one)
                for k in b if k not in ("step", "total"))
    print(f"2 gloo processes vs 1: largest relative loss-term difference {worst:.1e}")

    model, cfg, _, meta = load_checkpoint(ddp_pt)
    assert meta["steps"] == STEPS and cfg.batch_frames == 32
    w_ddp = torch.load(ddp_pt, weights_only=True)["state_dict"]
    w_one = torch.load(one_pt, weights_only=True)["state_dict"]
    assert list(w_ddp) == list(w_one)  # model.module's keys, no "module." prefix
    # measured max |dw| 5.5e-7 after 4 Adam steps (lr 1e-3)
    for k in w_one:
        torch.testing.assert_close(w_ddp[k], w_one[k], rtol=0, atol=1e-4, msg=k)
