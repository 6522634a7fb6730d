"""Training on the model's own rollouts (hybrid_vb.model.bptt): a window started from the stored
rollout state continues that rollout exactly; its loss equals an independent numpy computation
from the full rollout; gradients reach the weights; train --bptt runs and starts from --init."""

import numpy as np
import pytest
import torch

from hybrid_vb import geometry as geo
from hybrid_vb import train as T
from hybrid_vb.data.render import RenderConfig, random_cameras, render_scene
from hybrid_vb.model import ModelConfig, TrainConfig, load_checkpoint
from hybrid_vb.model.bptt import RolloutWindows, roll_windows, window_loss
from hybrid_vb.model.checkpoint import build_model, save_checkpoint
from hybrid_vb.model.rollout import rollout_sequences

K = 5


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    seqs = [s for s in render_scene("hotel", "intra", "val", RenderConfig(condition="noisy"))
            if s.N > 1 and s.T > K + 3][:5]
    model = build_model(ModelConfig()).eval()
    win = RolloutWindows(seqs, K)
    win.refresh(model)
    return seqs, model, win


def test_windows_continue_the_full_rollout(setup):
    seqs, model, win = setup
    full = rollout_sequences(model, seqs)
    rng = np.random.default_rng(3)
    pick = win.starts[rng.choice(len(win.starts), size=6, replace=False)]
    wins, start = win.windows_at(pick)
    with torch.no_grad():
        eng, hist = roll_windows(model, wins, start)
    for b, (i, t0) in enumerate(pick):
        N = seqs[i].N
        for k in range(K + 1):
            cam = hist[k].cam[b].double().numpy()
            np.testing.assert_allclose(cam, full[i]["camera"][t0 + k], atol=2e-4)
            est = (hist[k].has_state[b, :N] | eng.obs[b, k, :N]).numpy()
            ref = full[i]["positions"][t0 + k]
            np.testing.assert_array_equal(est, np.isfinite(ref[:, 0]))
            np.testing.assert_allclose(hist[k].pos[b, :N].double().numpy()[est], ref[est],
                                       atol=2e-4)


def test_loss_equals_an_independent_computation(setup):
    seqs, model, win = setup
    full = rollout_sequences(model, seqs)
    pick = win.starts[np.random.default_rng(1).choice(len(win.starts), 4, replace=False)]
    wins, start = win.windows_at(pick)
    with torch.no_grad():
        got = window_loss(model, wins, start, yaw_weight=5.0)
    cam_terms, ped_sum, ped_n = [], 0.0, 0
    for i, t0 in pick:
        est, gt = full[i]["camera"], seqs[i].gt_camera
        for k in range(1, K + 1):
            d = geo.pose_between(est[t0], est[t0 + k]) - geo.pose_between(gt[t0], gt[t0 + k])
            cam_terms.append(np.hypot(d[0], d[1]) + 5.0 * abs(geo.wrap_angle(d[2])))
            p = full[i]["positions"][t0 + k]
            q = seqs[i].gt_positions[t0 + k]
            ok = np.isfinite(p[:, 0]) & np.isfinite(q[:, 0])
            e = geo.transform_to(est[t0], p[ok]) - geo.transform_to(gt[t0], q[ok])
            ped_sum += np.linalg.norm(e, axis=-1).sum()
            ped_n += int(ok.sum())
    assert float(got["cam"]) == pytest.approx(np.mean(cam_terms), rel=1e-4, abs=1e-5)
    assert float(got["ped"]) == pytest.approx(ped_sum / ped_n, rel=1e-4, abs=1e-5)
    assert float(got["cam"]) > 0 and float(got["ped"]) > 0


def test_gradients_reach_the_weights(setup):
    seqs, model, win = setup
    model.zero_grad()
    wins, start = win.sample(np.random.default_rng(2), 3)
    loss = window_loss(model, wins, start)
    (loss["cam"] + loss["ped"]).backward()
    norms = [p.grad.norm().item() for p in model.parameters() if p.grad is not None]
    assert len(norms) > 0.5 * len(list(model.parameters())) and max(norms) > 0
    assert all(np.isfinite(norms))


def test_windows_need_one_frame_and_a_refresh(setup):
    seqs = setup[0]
    with pytest.raises(ValueError, match="K >= 1"):
        RolloutWindows(seqs, 0)
    with pytest.raises(RuntimeError, match="refresh"):
        RolloutWindows(seqs, 2).sample(np.random.default_rng(0), 2)


def test_train_bptt_from_init(tmp_path, setup):
    seqs, model, _ = setup
    init = tmp_path / "init.pt"
    save_checkpoint(init, model, TrainConfig())
    cfg = TrainConfig(max_steps=4, eval_every=2, batch_frames=16, bptt_frames=3, bptt_batch=2,
                      bptt_refresh=2, select="rollout", init=str(init))
    out = tmp_path / "m.pt"
    summary = T.train(cfg, out, quiet=True, train_seqs=seqs[:3], val_seqs=seqs[3:],
                      log=lambda m: None)
    assert summary["steps"] == 4
    best = summary["best"]
    assert best["score"] == pytest.approx(best["ro_dx"] + best["ro_dt"])
    trained, cfg2, _, _ = load_checkpoint(out)
    assert cfg2.bptt_frames == 3 and cfg2.init == str(init)
    moved = sum(float((a - b).abs().sum()) for a, b in
                zip(trained.state_dict().values(), model.state_dict().values()))
    assert moved > 0
    bad = TrainConfig(max_steps=1, init=str(init), model=ModelConfig(d_model=16))
    with pytest.raises(T.HybridVBError, match="--init.*differs"):
        T.train(bad, tmp_path / "x.pt", quiet=True, train_seqs=seqs[:3], val_seqs=seqs[3:])
    from hybrid_vb.model.ensemble import Ensemble

    ens = tmp_path / "ens.pt"  # an ensemble is no single network to start from
    save_checkpoint(ens, Ensemble([model, model]), TrainConfig())
    with pytest.raises(T.HybridVBError, match="--init.*an ensemble"):
        T.train(TrainConfig(max_steps=1, init=str(ens)), tmp_path / "y.pt", quiet=True,
                train_seqs=seqs[:3], val_seqs=seqs[3:])


def test_train_cli_refuses_bad_rollout_flags(tmp_path, capsys):
    base = ["--scene", "hotel", "--split", "intra", "--out", str(tmp_path / "x.pt")]
    assert T.main(base + ["--bptt", "-1"]) == 2
    assert "--bptt" in capsys.readouterr().err
    assert T.main(base + ["--init", str(tmp_path / "none.pt")]) == 2
    assert "--init" in capsys.readouterr().err


def test_part_cameras_are_random_and_apart():
    cfg = TrainConfig(cameras=3, camera_seed=5)
    tr, va = T.part_cameras(cfg, "train"), T.part_cameras(cfg, "val")
    assert tr == random_cameras(3, 5) and va == random_cameras(3, 6) and tr != va
    assert T.part_cameras(TrainConfig(), "train") is None


def test_ema_checkpoint_is_the_average_of_the_weights(tmp_path, setup):
    # one step from --init: the saved weights are decay * start + (1 - decay) * after the step,
    # the step itself taken from the same run without --ema (same seed, same batch)
    seqs, model, _ = setup
    init = tmp_path / "init.pt"
    save_checkpoint(init, model, TrainConfig())
    kw = dict(max_steps=1, eval_every=1, batch_frames=16, init=str(init))
    runs = {}
    for ema in (0.0, 0.25):
        out = tmp_path / f"m{ema}.pt"
        T.train(TrainConfig(ema=ema, **kw), out, quiet=True, train_seqs=seqs[:3],
                val_seqs=seqs[3:], log=lambda m: None)
        runs[ema] = load_checkpoint(out)
    assert runs[0.25][1].ema == 0.25
    start = model.state_dict()
    stepped = runs[0.0][0].state_dict()
    for k, v in runs[0.25][0].state_dict().items():
        if v.is_floating_point():
            torch.testing.assert_close(v, 0.25 * start[k] + 0.75 * stepped[k], rtol=0, atol=1e-6)
    assert any(float((stepped[k] - start[k]).abs().max()) > 1e-6 for k in start)
    with pytest.raises(T.HybridVBError, match="--ema"):
        T.train(TrainConfig(ema=1.0, **kw), tmp_path / "x.pt", quiet=True,
                train_seqs=seqs[:3], val_seqs=seqs[3:])
