"""Test-time mirror averaging (model/mirror.py): the mirror is the ground frame's y -> -y, the
wrapper is symmetric, keeps the engine's invariances, and round-trips through checkpoints."""

import numpy as np
import pytest
import torch

from hybrid_vb import geometry as geo
from hybrid_vb.data import render as R
from hybrid_vb.model import ModelConfig, TrainConfig, build_model, load_checkpoint, save_checkpoint
from hybrid_vb.model.dataset import FrameDataset
from hybrid_vb.model.features import image_features
from hybrid_vb.model.mirror import MirrorAveraged, mirror_inputs, mirror_outputs
from hybrid_vb.model.rollout import one_step, rollout_sequences


@pytest.fixture(scope="module")
def seqs():
    cfg = R.RenderConfig(condition="noisy")
    return [s for s in R.render_scene("students", "intra", "val", cfg, seed=1) if s.N > 2][:4]


@pytest.fixture(scope="module")
def inp(seqs):
    ds = FrameDataset(seqs, 5)
    return ds.batch(np.arange(min(len(ds), 24)))["inputs"]


def net():
    torch.manual_seed(0)
    m = build_model(ModelConfig())
    for p in m.parameters():  # non-zero heads so that every input matters
        torch.nn.init.normal_(p, std=0.1) if p.dim() > 1 else None
    return m.eval()


def transmotion():
    torch.manual_seed(0)
    m = build_model(ModelConfig(kind="transmotion"))
    for p in m.parameters():  # non-zero heads so that every input matters
        torch.nn.init.normal_(p, std=0.1) if p.dim() > 1 else None
    return m.eval()


def test_a_mirror_averaged_transmotion_is_symmetric_and_runs_the_protocol(inp, seqs,
                                                                          tmp_path):
    """average_outputs read the ego's yaw of every prediction: a TransMotion (no ego) that
    is mirror-averaged (scripts/mirror_average.py writes one) failed with KeyError 'ego'."""
    m, plain = MirrorAveraged(transmotion()), transmotion()
    a = m(inp)
    b = mirror_outputs(m(mirror_inputs(inp)))
    act = a["active"]
    assert "ego" not in a and act.any()
    p1, p2 = plain(inp), mirror_outputs(plain(mirror_inputs(inp)))
    assert (p1["pos_world"][act] - p2["pos_world"][act]).abs().max() > 1e-3  # not symmetric
    for k in ("pos_world", "vel_world", "pos_cov", "vel_cov"):
        assert torch.isfinite(a[k][act]).all(), k
        torch.testing.assert_close(a[k][act], b[k][act])
        torch.testing.assert_close(a[k][act], 0.5 * (p1[k][act] + p2[k][act]))
    L = a["pos_chol"][act]
    torch.testing.assert_close(L @ L.transpose(-1, -2), a["pos_cov"][act])
    cfg = TrainConfig(model=ModelConfig(kind="transmotion", mirror_average=True))
    loaded = load_checkpoint(save_checkpoint(tmp_path / "tm.pt", m, cfg))[0]
    assert isinstance(loaded, MirrorAveraged)
    for r, s in zip(one_step(loaded, seqs[:2]), seqs[:2]):
        assert np.isfinite(r["positions"][0][s.observed[0]]).all()
        assert np.isfinite(r["positions"][1:]).any()


def test_mirrored_image_is_the_mirrored_ground_frame():
    """A person at (a, b) seen in a mirror about the principal column is the box of (a, -b);
    and the back-projected feet of mirrored boxes are the mirrored feet."""
    rng = np.random.default_rng(3)
    K = np.array([[700.0, 0, 655.3], [0, 690.0, 361.2], [0, 0, 1]])
    p = np.c_[rng.uniform(2, 15, 20), rng.uniform(-6, 6, 20)]
    box = geo.box_from_ground(p, 1.7, 0.5, 1.4, K)
    mirrored = geo.box_from_ground(p * [1, -1], 1.7, 0.5, 1.4, K)
    cx = K[0, 2]
    np.testing.assert_allclose(mirrored, np.c_[2 * cx - box[:, 2], box[:, 1],
                                               2 * cx - box[:, 0], box[:, 3]], atol=1e-9)
    t = lambda a: torch.from_numpy(a)[None]  # noqa: E731
    obs = torch.ones(1, 20, dtype=torch.bool)
    h = torch.tensor([1.4], dtype=torch.float64)
    f = image_features(t(box), obs, t(K), h, h + 0.3)["foot"]
    fm = image_features(t(mirrored), obs, t(K), h, h + 0.3)["foot"]
    torch.testing.assert_close(fm, f * torch.tensor([1.0, -1.0], dtype=f.dtype))


def test_mirror_is_an_involution(inp):
    twice = mirror_inputs(mirror_inputs(inp))
    for f in inp.__dataclass_fields__:  # pixels in float32: 2 cx - (2 cx - u) rounds
        torch.testing.assert_close(getattr(twice, f), getattr(inp, f), rtol=1e-5, atol=2e-4)
    out = net()(inp)
    back = mirror_outputs(mirror_outputs(out))
    for k in back:
        torch.testing.assert_close(back[k], out[k])


def test_the_average_is_symmetric_and_between_the_two(inp):
    """f_avg(mirror x) = mirror f_avg(x), which the plain network is not; the averaged ego
    lies halfway between the two opinions; covariances stay SPD with consistent factors."""
    m, plain = MirrorAveraged(net()), net()
    a = m(inp)
    b = mirror_outputs(m(mirror_inputs(inp)))
    act = a["active"]
    for k in ("ego", "ego_cov"):
        torch.testing.assert_close(a[k], b[k])
    for k in ("pos", "vel", "pos_cov"):
        torch.testing.assert_close(a[k][act], b[k][act])
    p1, p2 = plain(inp), mirror_outputs(plain(mirror_inputs(inp)))
    assert (p1["ego"] - p2["ego"]).abs().max() > 1e-3  # the plain network is not symmetric
    torch.testing.assert_close(a["ego"][:, :2], 0.5 * (p1["ego"][:, :2] + p2["ego"][:, :2]))
    yaw = geo.wrap_angle(p1["ego"][:, 2] + 0.5 * geo.wrap_angle(p2["ego"][:, 2]
                                                                - p1["ego"][:, 2]))
    torch.testing.assert_close(a["ego"][:, 2], yaw)
    assert (torch.linalg.eigvalsh(a["pos_cov"][act]) > 0).all()
    L = a["pos_chol"][act]
    torch.testing.assert_close(L @ L.transpose(-1, -2), a["pos_cov"][act])


def test_batched_and_single_rollouts_agree(seqs):
    m = MirrorAveraged(net())
    together = rollout_sequences(m, seqs, batch_size=64)
    alone = [rollout_sequences(m, [s])[0] for s in seqs]
    for a, b in zip(together, alone):
        np.testing.assert_allclose(a["camera"], b["camera"], atol=1e-5)
        np.testing.assert_allclose(a["positions"], b["positions"], atol=1e-5)


def test_checkpoint_flag_wraps_on_load_and_saves_the_network(tmp_path):
    cfg = TrainConfig(model=ModelConfig(mirror_average=True))
    p = save_checkpoint(tmp_path / "m.pt", MirrorAveraged(net()), cfg)
    m, tcfg, _, _ = load_checkpoint(p)
    assert isinstance(m, MirrorAveraged) and tcfg.model.mirror_average
    bare, _, _, _ = load_checkpoint(p, plain=True)
    assert not isinstance(bare, MirrorAveraged)
    for k, v in net().state_dict().items():
        torch.testing.assert_close(bare.state_dict()[k], v)


def test_one_pass_over_both_frames_equals_two_passes(inp):
    """The wrapper runs the frames and their mirrors as one batch; each row is the two-pass
    average up to float rounding, for a batch (rows of different masks: padded) and for one
    frame alone (the frame and its mirror share a mask: the unobserved tokens are dropped, as
    in a plain pass over one frame)."""
    plain = net()
    m = MirrorAveraged(plain)
    for x in (inp, type(inp)(**{f: getattr(inp, f)[3:4] for f in inp.__dataclass_fields__})):
        a = m(x)
        p1, p2 = plain(x), mirror_outputs(plain(mirror_inputs(x)))
        act = a["active"]
        assert act.any()
        torch.testing.assert_close(a["ego"][:, :2], 0.5 * (p1["ego"][:, :2] + p2["ego"][:, :2]))
        for k in ("pos", "vel", "pos_cov", "vel_cov"):
            torch.testing.assert_close(a[k][act], 0.5 * (p1[k][act] + p2[k][act]))
        torch.testing.assert_close(a["ego_cov"], 0.5 * (p1["ego_cov"] + p2["ego_cov"]))
