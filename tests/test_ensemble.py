"""Test-time ensembles (model/ensemble.py): the average of its members' predictions, the same
network twice is that network, and the members round-trip through checkpoints."""

import numpy as np
import pytest
import torch

from hybrid_vb import geometry as geo
from hybrid_vb.data import render as R
from hybrid_vb.errors import ConfigError
from hybrid_vb.model import ModelConfig, TrainConfig, build_model, load_checkpoint, save_checkpoint
from hybrid_vb.model.dataset import FrameDataset
from hybrid_vb.model.ensemble import Ensemble, bare
from hybrid_vb.model.mirror import MirrorAveraged
from hybrid_vb.model.rollout import rollout_sequences


@pytest.fixture(scope="module")
def seqs():
    cfg = R.RenderConfig(condition="noisy")
    return [s for s in R.render_scene("students", "intra", "val", cfg, seed=1) if s.N > 2][:3]


@pytest.fixture(scope="module")
def inp(seqs):
    ds = FrameDataset(seqs, 5)
    return ds.batch(np.arange(min(len(ds), 24)))["inputs"]


def net(seed: int):
    torch.manual_seed(seed)
    m = build_model(ModelConfig())
    for p in m.parameters():  # non-zero heads so that every input matters
        torch.nn.init.normal_(p, std=0.1) if p.dim() > 1 else None
    return m.eval()


def test_the_average_of_two_networks(inp):
    """Means and covariances are the members' means; the yaw is averaged on the circle;
    the Cholesky factors are those of the averaged covariances."""
    a, b = net(0), net(1)
    e = Ensemble([a, b])(inp)
    oa, ob = a(inp), b(inp)
    act = e["active"]
    assert (oa["ego"] - ob["ego"]).abs().max() > 1e-3  # two different opinions
    torch.testing.assert_close(e["ego"][:, :2], 0.5 * (oa["ego"][:, :2] + ob["ego"][:, :2]))
    yaw = geo.wrap_angle(oa["ego"][:, 2] + 0.5 * geo.wrap_angle(ob["ego"][:, 2]
                                                                - oa["ego"][:, 2]))
    torch.testing.assert_close(e["ego"][:, 2], yaw)
    for k in ("ego_cov", "pos", "vel", "pos_cov", "vel_cov"):
        got, want = e[k], 0.5 * (oa[k] + ob[k])
        if k != "ego_cov":
            got, want = got[act], want[act]
        torch.testing.assert_close(got, want)
    L = e["pos_chol"][act]
    torch.testing.assert_close(L @ L.transpose(-1, -2), e["pos_cov"][act])


def test_an_ensemble_of_two_transmotions_is_their_average(inp):
    """average_outputs read the ego's yaw, which a TransMotion does not predict: an ensemble
    of two (scripts/make_ensemble.py writes one) failed with KeyError 'ego'."""
    def tm(seed):
        torch.manual_seed(seed)
        m = build_model(ModelConfig(kind="transmotion"))
        for p in m.parameters():
            torch.nn.init.normal_(p, std=0.1) if p.dim() > 1 else None
        return m.eval()

    a, b = tm(0), tm(1)
    e = Ensemble([a, b])(inp)
    oa, ob = a(inp), b(inp)
    act = e["active"]
    assert "ego" not in e and act.any()
    assert (oa["pos_world"][act] - ob["pos_world"][act]).abs().max() > 1e-3
    for k in ("pos_world", "vel_world", "pos_cov", "vel_cov"):
        torch.testing.assert_close(e[k][act], 0.5 * (oa[k][act] + ob[k][act]))
    L = e["vel_chol"][act]
    torch.testing.assert_close(L @ L.transpose(-1, -2), e["vel_cov"][act])


def test_one_network_twice_is_that_network(seqs):
    m = MirrorAveraged(net(0))
    alone = rollout_sequences(m, seqs)
    twice = rollout_sequences(Ensemble([m, m]), seqs)
    for x, y in zip(alone, twice):
        np.testing.assert_allclose(y["camera"], x["camera"], atol=1e-6)
        np.testing.assert_allclose(y["positions"], x["positions"], atol=1e-6, equal_nan=True)


def test_members_round_trip_through_a_checkpoint(tmp_path, inp):
    cfg = TrainConfig(model=ModelConfig(mirror_average=True))
    ens = Ensemble([MirrorAveraged(net(0)), MirrorAveraged(net(1))])
    p = save_checkpoint(tmp_path / "e.pt", ens, cfg)
    blob = torch.load(p, weights_only=True)
    assert len(blob["members"]) == 1
    m, _, _, _ = load_checkpoint(p)
    assert isinstance(m, Ensemble) and all(isinstance(x, MirrorAveraged) for x in m.members)
    for k, v in ens(inp).items():
        torch.testing.assert_close(m(inp)[k], v)
    plain, _, _, _ = load_checkpoint(p, plain=True)  # bare networks, still both
    assert [type(x) for x in bare(plain)] == [type(net(0))] * 2
    for got, want in zip(bare(plain), (net(0), net(1))):
        for k, v in want.state_dict().items():
            torch.testing.assert_close(got.state_dict()[k], v)
    single = save_checkpoint(tmp_path / "s.pt", net(0), TrainConfig())  # no members key
    assert "members" not in torch.load(single, weights_only=True)


def test_members_that_do_not_fit_are_one_line_errors(tmp_path):
    p = save_checkpoint(tmp_path / "e.pt", Ensemble([net(0), net(1)]), TrainConfig())
    blob = torch.load(p, weights_only=True)
    blob["members"][0] = {"nonsense": torch.zeros(2)}
    torch.save(blob, p)
    with pytest.raises(ConfigError, match="member 1's weights do not fit") as e:
        load_checkpoint(p)
    assert "\n" not in str(e.value)
    blob["members"][0] = {k: v.clone() for k, v in blob["state_dict"].items()}
    blob["members"][0]["null_token"][0, 0, 3] = float("inf")
    torch.save(blob, p)
    with pytest.raises(ConfigError, match=r"member 1's weights hold non-finite values "
                       r"\(null_token: 1 of \d+ entries NaN or inf; a damaged file\?\)$"):
        load_checkpoint(p)
    blob["members"] = "not a list"
    torch.save(blob, p)
    with pytest.raises(ConfigError, match="'members' is not a list"):
        load_checkpoint(p)
