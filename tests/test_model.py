"""ViewBirdiformer / TransMotion: shapes, padding invariance, permutation equivariance,
overfitting a tiny batch, checkpoints, rollout without ground truth, the relative transform."""

from pathlib import Path

import numpy as np
import pytest
import torch

from hybrid_vb import geometry as geo
from hybrid_vb.data import render as R
from hybrid_vb.model import ModelConfig, TrainConfig, build_model, load_checkpoint, save_checkpoint
from hybrid_vb.model.dataset import FrameDataset, perturb_inputs
from hybrid_vb.model.features import FrameInputs, ego_least_squares, relative_state
from hybrid_vb.model.losses import Criterion
from hybrid_vb.model.rollout import Engine, one_step, rollout_sequences

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _seeded_torch():
    """Each test starts from the same torch seed, whatever ran before it (no seed at import)."""
    torch.manual_seed(0)


@pytest.fixture(scope="module")
def seqs():
    cfg = R.RenderConfig(condition="noisy")
    out = [s for s in R.render_scene("students", "intra", "val", cfg, seed=1) if s.N > 2]
    return out[:6]


@pytest.fixture(scope="module")
def batch(seqs):
    ds = FrameDataset(seqs, 5)
    return ds, ds.batch(np.arange(min(len(ds), 24)))


def model(kind="viewbirdiformer", **kw):
    torch.manual_seed(0)
    m = build_model(ModelConfig(kind=kind, **kw))
    # non-zero heads so that every input matters
    for p in m.parameters():
        torch.nn.init.normal_(p, std=0.1) if p.dim() > 1 else None
    return m.eval()


def test_output_shapes(batch):
    _, b = batch
    inp = b["inputs"]
    B, N = inp.obs.shape
    out = model()(inp)
    assert out["ego"].shape == (B, 3) and out["ego_cov"].shape == (B, 3, 3)
    assert out["pos"].shape == (B, N, 2) and out["pos_cov"].shape == (B, N, 2, 2)
    assert out["vel"].shape == (B, N, 2) and out["vel_cov"].shape == (B, N, 2, 2)
    act = out["active"]
    assert torch.isfinite(out["pos"][act]).all() and torch.isfinite(out["ego"]).all()
    ev = torch.linalg.eigvalsh(out["pos_cov"][act])
    assert (ev > 0).all()
    tm = model("transmotion")(inp)
    assert tm["pos_world"].shape == (B, N, 2) and tm["pos_cov"].shape == (B, N, 2, 2)


def _pad(inp: FrameInputs, extra: int) -> FrameInputs:
    def pad(x):
        if x.dim() >= 2 and x.shape[1] == inp.obs.shape[1] and x.shape[0] == inp.obs.shape[0] \
                and x is not inp.intrinsics and x is not inp.prev_ego and x is not inp.ego_std \
                and x is not inp.prev_pose:
            shape = list(x.shape)
            shape[1] = extra
            fill = torch.full(shape, 123.0, dtype=x.dtype) if x.dtype != torch.bool else \
                torch.zeros(shape, dtype=torch.bool)
            return torch.cat([x, fill], 1)
        return x
    return inp.map(pad)


@pytest.mark.parametrize("kind", ["viewbirdiformer", "transmotion"])
def test_padding_invariance(batch, kind):
    _, b = batch
    inp = b["inputs"]
    m = model(kind)
    a = m(inp)
    p = m(_pad(inp, 7))
    N = inp.obs.shape[1]
    act = a["active"]
    key = "pos" if kind == "viewbirdiformer" else "pos_world"
    torch.testing.assert_close(p[key][:, :N][act], a[key][act], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(p["pos_cov"][:, :N][act], a["pos_cov"][act], atol=1e-5, rtol=1e-5)
    if kind == "viewbirdiformer":
        torch.testing.assert_close(p["ego"], a["ego"], atol=1e-5, rtol=1e-5)


def _behind_masks(inp: FrameInputs, fill: float) -> FrameInputs:
    """``inp`` with ``fill`` wherever a float field's mask is False (FrameInputs' docstring)."""
    masks = {"boxes": inp.obs, "boxes_prev": inp.obs_prev, "state_pos": inp.has_state,
             "state_vel": inp.has_vel & inp.has_state, "pos_std": inp.has_state,
             "vel_std": inp.has_state, "prev_ego": inp.has_prev_ego[:, None],
             "ego_std": inp.has_prev_ego[:, None]}
    kw = dict(inp.__dict__)
    for name, m in masks.items():
        x = kw[name]
        m = m[..., None] if m.dim() < x.dim() else m
        kw[name] = torch.where(m, x, torch.full_like(x, fill))
    return FrameInputs(**kw)


@pytest.mark.parametrize("kind", ["viewbirdiformer", "transmotion"])
@pytest.mark.parametrize("mirrored", [False, True])
def test_non_finite_values_behind_false_masks_change_no_output(batch, kind, mirrored):
    """NaN or inf where a mask is False (an inactive slot's stds, a frame's prev_ego without
    has_prev_ego) gave NaN for that row's ego and every active slot (0 * NaN), and a raw
    LinAlgError through the mirror; now they read as 0: the outputs are bitwise those of 0s."""
    from hybrid_vb.model.mirror import MirrorAveraged

    _, b = batch
    inp = b["inputs"]
    assert (~inp.active).any() and (~inp.has_prev_ego).any() and (inp.obs & ~inp.has_state).any()
    m = MirrorAveraged(model(kind)) if mirrored else model(kind)
    with torch.inference_mode():
        want = m(_behind_masks(inp, 0.0))
        act = want["active"]
        for fill in (float("nan"), float("inf"), -float("inf")):
            got = m(_behind_masks(inp, fill))
            assert torch.equal(got["active"], act)
            for k, v in want.items():
                if k in ("ego", "ego_cov", "ego_chol"):
                    assert torch.equal(got[k], v), (fill, k)
                elif k != "active":
                    assert torch.equal(got[k][act], v[act]), (fill, k)


def test_padding_invariance_single_sequence_vs_batch(seqs):
    """A sequence rolled out alone equals the same sequence inside a padded batch."""
    m = model()
    alone = rollout_sequences(m, seqs[:1])[0]
    together = rollout_sequences(m, seqs)[0]
    np.testing.assert_allclose(alone["camera"], together["camera"], atol=1e-4)
    ok = np.isfinite(alone["positions"])
    np.testing.assert_allclose(alone["positions"][ok], together["positions"][ok], atol=1e-3)


@pytest.mark.parametrize("kind", ["viewbirdiformer", "transmotion"])
def test_float64_inputs_are_cast_to_the_weights_dtype(batch, kind):
    """Double inputs (a caller's numpy arrays) give the float32 network's outputs, in float32
    (they raised 'mat1 and mat2 must have the same dtype'); the masks stay bool."""
    _, b = batch
    inp = b["inputs"]
    m = model(kind)
    a = m(inp)
    d = m(inp.map(lambda x: x.double() if x.is_floating_point() else x))
    assert a.keys() == d.keys()
    for k, v in a.items():
        assert d[k].dtype == v.dtype, k
        torch.testing.assert_close(d[k], v, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("kind", ["viewbirdiformer", "transmotion"])
def test_permutation_equivariance(batch, kind):
    _, b = batch
    inp = b["inputs"]
    N = inp.obs.shape[1]
    perm = torch.randperm(N, generator=torch.Generator().manual_seed(3))

    def permute(x):
        if x.dim() >= 2 and x.shape[1] == N and x is not inp.intrinsics and x is not inp.prev_ego \
                and x is not inp.ego_std and x is not inp.prev_pose:
            return x[:, perm]
        return x
    m = model(kind)
    a, p = m(inp), m(inp.map(permute))
    key = "pos" if kind == "viewbirdiformer" else "pos_world"
    act = a["active"][:, perm]
    torch.testing.assert_close(p[key][act], a[key][:, perm][act], atol=1e-5, rtol=1e-5)
    if kind == "viewbirdiformer":
        torch.testing.assert_close(p["ego"], a["ego"], atol=1e-5, rtol=1e-5)


def test_relative_transform_matches_geometry(batch):
    _, b = batch
    inp = b["inputs"]
    p, v = relative_state(inp)
    pose = inp.prev_pose.double().numpy()
    P = inp.state_pos.double().numpy()
    V = inp.state_vel.double().numpy()
    hs = inp.has_state.numpy()
    hv = (inp.has_vel & inp.has_state).numpy()
    ref_p = geo.transform_to(pose[:, None], P)
    ref_v = np.einsum("bji,bnj->bni", geo.rot2(pose[:, 2]), V)
    np.testing.assert_allclose(p.numpy()[hs], ref_p[hs], atol=1e-4)
    np.testing.assert_allclose(v.numpy()[hv], ref_v[hv], atol=1e-5)
    assert (p.numpy()[~hs] == 0).all()
    # and the ground-truth relative state moves the next positions by the true ego-motion
    gt_rel_next = b["pos_gt"].numpy()
    ok = (b["has_pos_gt"] & inp.has_state & inp.has_vel).numpy()
    assert np.median(np.linalg.norm((p + v).numpy()[ok] - gt_rel_next[ok], axis=-1)) < 0.2


def test_without_the_relative_transform_the_state_bases_are_zero(batch):
    """rel_transform=False feeds the t - 1 state in world coordinates; the residual bases of a
    track only in the state (p + v) and of the velocity (v) were those world values, read as
    the camera frame of t - 1 the heads predict in: off by the camera's motion since frame 0."""
    from dataclasses import replace

    _, b = batch
    inp = b["inputs"]
    moved = inp.prev_pose.abs().sum(-1) > 0.5  # prev_pose far from the identity
    so = inp.has_state & ~inp.obs & moved[:, None]
    hv = inp.has_state & inp.has_vel & moved[:, None]
    assert so.any() and hv.any()
    new = build_model(ModelConfig(rel_transform=False, ego_hint=False)).eval()  # zero heads
    assert new.cfg.norel_zero_base
    world = inp.state_pos + torch.where(inp.has_vel[..., None], inp.state_vel, 0.0)
    out = new(inp)
    assert (out["pos"][so] - world[so]).norm(dim=-1).min() > 0.5
    assert torch.equal(out["pos"][so], torch.zeros_like(out["pos"][so]))
    assert torch.equal(out["vel"][hv], torch.zeros_like(out["vel"][hv]))
    old = build_model(replace(new.cfg, norel_zero_base=False)).eval()  # the shipped ablation's
    old.load_state_dict(new.state_dict())
    legacy = old(inp)
    torch.testing.assert_close(legacy["pos"][so], world[so])
    torch.testing.assert_close(legacy["vel"][hv], inp.state_vel[hv])


def test_a_saved_config_without_norel_zero_base_keeps_the_world_bases():
    """The shipped "w/o RelTransform" checkpoints were trained with the world-frame bases:
    their config (no such field) loads as norel_zero_base False, every other as True."""
    assert ModelConfig.from_dict({"rel_transform": False}).norel_zero_base is False
    assert ModelConfig.from_dict({"rel_transform": True}).norel_zero_base is True
    assert ModelConfig.from_dict({}).norel_zero_base is True
    assert ModelConfig.from_dict(ModelConfig(rel_transform=False).to_dict()).norel_zero_base
    ck = ROOT / "hybrid_vb" / "checkpoints"
    saved = torch.load(ck / "abl_norel_eth_noisy.pt", weights_only=True)
    assert "norel_zero_base" not in saved["config"]["model"]
    net, tcfg, _, _ = load_checkpoint(ck / "abl_norel_eth_noisy.pt")
    assert not tcfg.model.rel_transform and tcfg.model.norel_zero_base is False
    assert load_checkpoint(ck / "vb_i_all_noisy.pt")[1].model.norel_zero_base is True
    # and the flag is what its network runs with: the zero bases would move its tracks
    from dataclasses import replace

    from hybrid_vb.sequence import load_sequence

    seq = load_sequence(ROOT / "examples" / "eth_noisy.npz")
    inp = FrameDataset([seq], 5).batch(np.arange(seq.T - 1))["inputs"]
    zero = build_model(replace(tcfg.model, norel_zero_base=True)).eval()
    zero.load_state_dict(net.state_dict())
    so = inp.has_state & ~inp.obs
    assert so.any()
    with torch.inference_mode():
        d = (net(inp)["pos"][so] - zero(inp)["pos"][so]).norm(dim=-1)
    assert d.median() > 0.5


def test_ego_least_squares_recovers_exact_motion():
    g = torch.Generator().manual_seed(1)
    B, N = 5, 6
    q = torch.rand(B, N, 2, generator=g, dtype=torch.float64) * 10 + torch.tensor([1.0, -5.0],
                                                                                 dtype=torch.float64)
    d = torch.tensor([[0.5, 0.1, 0.2]], dtype=torch.float64).repeat(B, 1)
    m = geo.transform_from(d[:, None], q)
    w = torch.ones(B, N, dtype=torch.float64)
    est, cov = ego_least_squares(q, m, w, torch.zeros(B, 3, dtype=torch.float64),
                                 torch.full((B, 3), 1e-9, dtype=torch.float64), iters=5)
    torch.testing.assert_close(est, d, atol=1e-7, rtol=0)
    assert torch.isfinite(cov).all()


def _ego_residuals(x, q, m, w, prior_mean, prior_prec):
    """The whitened residuals of ego_least_squares' problem, stacked: sqrt(w_i) (R(x) q_i +
    t - m_i) per slot and sqrt(prec) (x - prior_mean) (one batch entry)."""
    c, s = torch.cos(x[2]), torch.sin(x[2])
    R = torch.stack([torch.stack([c, -s]), torch.stack([s, c])])
    r = (q @ R.T + x[:2] - m) * w.sqrt()[:, None]
    return torch.cat([r.reshape(-1), prior_prec.sqrt() * (x - prior_mean)])


def test_ego_least_squares_normal_matrix_against_autograd_jacobians():
    """At noisy data (seeded) with uneven weights and unused slots: the returned covariance is
    the inverse of J^T J at the last linearisation point (one iteration: the prior mean), J the
    autograd Jacobian of the stacked whitened residuals; after enough iterations the estimate
    zeroes the autograd gradient of the cost and the covariance is (J^T J)^-1 at it."""
    g = torch.Generator().manual_seed(7)
    B, N = 4, 7
    f64 = dict(dtype=torch.float64)
    q = torch.rand(B, N, 2, generator=g, **f64) * 8 + torch.tensor([1.0, -4.0], **f64)
    d = torch.cat([torch.rand(B, 2, generator=g, **f64) - 0.5,
                   torch.rand(B, 1, generator=g, **f64) - 0.5], 1)
    m = geo.transform_from(d[:, None], q) + 0.3 * torch.randn(B, N, 2, generator=g, **f64)
    w = torch.rand(B, N, generator=g, **f64) * 4 + 0.5
    w[:, -2:] = 0.0  # unused slots
    prior_mean = 0.2 * torch.randn(B, 3, generator=g, **f64)
    prior_prec = torch.rand(B, 3, generator=g, **f64) * 2 + 0.1
    for iters in (1, 12):
        est, cov = ego_least_squares(q, m, w, prior_mean, prior_prec, iters=iters)
        for b in range(B):
            args = (q[b], m[b], w[b], prior_mean[b], prior_prec[b])
            at = prior_mean[b] if iters == 1 else est[b]
            J = torch.autograd.functional.jacobian(lambda x: _ego_residuals(x, *args), at)
            r = _ego_residuals(at, *args)
            assert float(r.norm()) > 0.3  # not at a zero of the residuals
            torch.testing.assert_close(cov[b], torch.linalg.inv(J.T @ J), rtol=1e-6, atol=1e-12)
            if iters > 1:
                grad = J.T @ r  # of 0.5 |r|^2
                assert float(grad.abs().max()) < 1e-8


@pytest.mark.parametrize("dim", [2, 3])
def test_gaussian_nll_against_torch_multivariate_normal(dim):
    """gaussian_nll = -log N(r; 0, L L^T) - (D / 2) log(2 pi), the density from
    torch.distributions.MultivariateNormal(scale_tril=L), at seeded random residuals and
    lower factors (batched)."""
    from hybrid_vb.model.losses import gaussian_nll

    g = torch.Generator().manual_seed(10 + dim)
    f64 = dict(dtype=torch.float64)
    L = torch.tril(torch.randn(6, 5, dim, dim, generator=g, **f64), -1)
    L = L + torch.diag_embed(torch.rand(6, 5, dim, generator=g, **f64) * 2 + 0.05)
    r = 2 * torch.randn(6, 5, dim, generator=g, **f64)
    want = -torch.distributions.MultivariateNormal(torch.zeros(dim, **f64), scale_tril=L) \
        .log_prob(r) - 0.5 * dim * np.log(2 * np.pi)
    got = gaussian_nll(r, L)
    assert got.shape == (6, 5)
    torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)


def test_overfit_tiny_batch(batch):
    ds, _ = batch
    b = ds.batch(np.arange(8))
    torch.manual_seed(0)
    m = build_model(ModelConfig())
    crit = Criterion(TrainConfig())
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    first = None
    for _ in range(300):
        loss = crit(m(b["inputs"]), b, 1.0)
        opt.zero_grad()
        loss["total"].backward()
        opt.step()
        first = first if first is not None else {k: float(v.detach()) for k, v in loss.items()}
    last = {k: float(v.detach()) for k, v in crit(m(b["inputs"]), b, 1.0).items()}
    assert last["traj"] < 0.3 * first["traj"]
    assert last["ego"] < 0.3 * first["ego"]
    assert last["nll"] < first["nll"]


def test_the_likelihood_loss_reaches_only_the_covariance_heads(batch):
    """The NLL trains the variances only: no gradient of it reaches a parameter that sets a
    mean (the ego covariance head read the hint's variances attached, so the NLL moved
    hint_log_std, prior_log_std and first_prior_*, which also set the ego mean)."""
    ds, _ = batch
    b = ds.batch(np.arange(8))
    m = model().train()
    assert m.cfg.ego_hint and m.cfg.rel_transform  # the hint, and its variances, are computed
    losses = Criterion(TrainConfig())(m(b["inputs"]), b, 1.0)
    losses["nll"].backward()
    reached = [n for n, p in m.named_parameters()
               if "_cov_head." not in n and p.grad is not None and bool(p.grad.abs().sum() > 0)]
    assert reached == []
    assert m.ego_cov_head[-1].weight.grad.abs().sum() > 0  # the NLL does train the heads


def test_perturbation_changes_state_only(batch):
    _, b = batch
    cfg = TrainConfig(perturb_prob=1.0)
    p = perturb_inputs(b["inputs"], cfg, torch.Generator().manual_seed(0))
    assert not torch.equal(p.state_pos, b["inputs"].state_pos)
    assert torch.equal(p.boxes, b["inputs"].boxes)
    assert (p.pos_std >= 0).all() and (p.pos_std > 0).any()


def test_checkpoint_round_trip_weights_only(tmp_path, batch):
    _, b = batch
    m = model()
    cfg = TrainConfig(model=ModelConfig())
    path = save_checkpoint(tmp_path / "m.pt", m, cfg, calibration={"ego": 1.5}, meta={"x": 1})
    blob = torch.load(path, weights_only=True)
    assert blob["config"]["model"]["d_model"] == 32
    m2, cfg2, calib, meta = load_checkpoint(path)
    assert calib == {"ego": 1.5} and meta == {"x": 1} and cfg2.model == cfg.model
    torch.testing.assert_close(m2(b["inputs"])["pos"], m(b["inputs"])["pos"])


def test_rollout_reads_no_ground_truth(seqs):
    m = model()
    bare = [s.without_ground_truth() for s in seqs]
    assert all(s.gt_camera is None and s.gt_positions is None for s in bare)
    a = rollout_sequences(m, bare)
    b = rollout_sequences(m, seqs)
    for x, y, s in zip(a, b, seqs):
        np.testing.assert_array_equal(x["camera"], y["camera"])
        assert x["positions"].shape == (s.T, s.N, 2)
        np.testing.assert_allclose(x["camera"][0], 0)
        assert np.isfinite(x["positions"][s.observed]).all()


def test_one_step_frame_zero_and_camera(seqs):
    m = model()
    res = one_step(m, seqs)
    for r, s in zip(res, seqs):
        np.testing.assert_allclose(r["camera"][0], 0)
        assert np.isfinite(r["positions"][s.observed]).all()
        assert np.isfinite(r["camera"]).all()


def test_engine_state_tracks_leave_after_keep_frames(seqs):
    m = model()
    eng = Engine(m, seqs[:1])
    st = eng.initial_state()
    for t in range(1, eng.T):
        st = eng.update(t, st, eng.predict(t, st))
        seen = eng.obs[0, max(0, t - 4):t + 1].any(0)
        assert torch.equal(st.has_state[0], seen)


def test_engine_compaction_equals_padded_call(seqs):
    """The one-sequence engine feeds only active slots; the result equals the padded call."""
    m = model()
    eng = Engine(m, seqs[:1])
    st = eng.initial_state()
    for t in range(1, 4):
        inp = eng.inputs(t, st)
        with torch.inference_mode():
            full = m(inp)
        comp = eng.predict(t, st)
        act = inp.active
        assert not act.all()  # some slots are inactive, so compaction happens
        torch.testing.assert_close(comp["pos"][act], full["pos"][act], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(comp["ego"], full["ego"], atol=1e-5, rtol=1e-5)
        st = eng.update(t, st, comp)


@pytest.mark.parametrize("dim", [2, 3])
def test_chol_from_params_builds_the_lower_factor_entry_by_entry(dim):
    from hybrid_vb.model.net import chol_from_params

    g = torch.Generator().manual_seed(dim)
    raw = torch.randn(5, 4, dim * (dim + 1) // 2, generator=g)
    L = chol_from_params(raw, dim, 0.3)
    assert L.shape == (5, 4, dim, dim)
    diag = torch.exp(raw[..., :dim].clamp(-8.0, 4.0)) * 0.3
    torch.testing.assert_close(torch.diagonal(L, dim1=-2, dim2=-1), diag)
    rows, cols = torch.tril_indices(dim, dim, -1)
    torch.testing.assert_close(L[..., rows, cols], raw[..., dim:] * 0.3)  # row by row
    assert torch.all(torch.triu(L, 1) == 0)
    with pytest.raises(ValueError):
        chol_from_params(raw, 4, 1.0)


def test_dataset_and_one_step_on_tracked_sequences():
    """False tracks (boxes without ground truth): no ground-truth state, no target, nothing
    NaN; the one-step protocol estimates them as new tracks and the metrics leave them out."""
    from hybrid_vb.metrics import error_terms, summarize

    cfg = R.RenderConfig(condition="tracked")
    seqs = [s for s in R.render_scene("hotel", "intra", "val", cfg, seed=0) if s.N > 2][:4]
    fp = [s.observed & np.isnan(s.gt_positions[..., 0]) for s in seqs]
    assert sum(int(f.sum()) for f in fp) > 0
    ds = FrameDataset(seqs, 5)
    b = ds.batch(np.arange(len(ds)))
    for k in ("pos_gt", "vel_gt", "ego_gt"):
        assert torch.isfinite(b[k]).all(), k
    for k, v in b["inputs"].__dict__.items():
        if torch.is_tensor(v) and v.is_floating_point():
            assert torch.isfinite(v).all(), k
    m = model()
    res = one_step(m, seqs)
    terms = []
    for r, s in zip(res, seqs):
        assert np.isfinite(r["positions"][s.observed]).all()
        terms.append(error_terms(s, r["camera"], r["positions"], "one-step",
                                 r["positions_cov"]))
    out = summarize(terms)
    assert np.isfinite(out["dx"]) and out["n_no_truth"] == sum(int(f.sum()) for f in fp)
