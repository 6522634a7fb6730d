"""The network-state hook of the online core (``OnlineCore(guide=...)``, used by the probes of
scripts/iterate_probe.py and scripts/state_guides.py): an identity hook changes nothing, a
hook that moves the state reaches the network's next prediction."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb import hybrid
from hybrid_vb.estimator import DEFAULT_CHECKPOINT
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.smoother import SmootherConfig


@pytest.fixture(scope="module")
def loaded():
    from test_batch import _short  # the README example's first frames

    model, tcfg, calib, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    return model, tcfg, SmootherConfig.from_dict(calib["smoother"]), _short(8)


def _run(loaded, guide):
    model, tcfg, cfg, seq = loaded
    preds = {}
    run = hybrid.run_rollout(model, seq, cfg, tcfg.smooth_states, guide=guide,
                             on_prediction=lambda t, p: preds.setdefault(t, p.ego.copy()))
    return run, preds


def test_identity_guide_changes_nothing_and_sees_every_frame_in_order(loaded):
    base, p0 = _run(loaded, None)
    seen = []

    def same(t, st):
        seen.append(t)
        return st

    run, p1 = _run(loaded, same)
    assert seen == list(range(loaded[3].T))
    np.testing.assert_array_equal(run.camera, base.camera)
    np.testing.assert_array_equal(run.positions, base.positions)
    assert all(np.array_equal(p0[t], p1[t]) for t in p0)


def test_a_moved_state_reaches_the_next_prediction(loaded):
    _, p0 = _run(loaded, None)

    def stop(t, st):  # the camera's last step forgotten: the network is told it stood still
        return replace(st, prev_ego=st.prev_ego * 0)

    _, p1 = _run(loaded, stop)
    assert np.array_equal(p0[1], p1[1])  # frame 1 reads frame 0's state (no step yet)
    later = [abs(p0[t][0] - p1[t][0]) for t in range(2, loaded[3].T)]
    assert max(later) > 1e-3, later


def test_camera_guide_keeps_every_track_where_the_camera_sees_it(loaded):
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    from state_guides import camera_guide

    from hybrid_vb import geometry as geo

    rng = np.random.default_rng(3)
    got = []

    def record(t, st):
        got.append((t, st))
        return st

    _run(loaded, record)
    shift = {t: rng.normal(0, [1.0, 1.0, 0.5]) for t, _ in got}
    guide = camera_guide(lambda t, old, step: geo.pose_compose(old, shift[t]))
    ident = camera_guide(lambda t, old, step: old)
    for t, st in got:
        same = ident(t, st)
        for f in ("cam", "pos", "vel", "prev_ego"):
            np.testing.assert_allclose(getattr(same, f).numpy(), getattr(st, f).numpy(),
                                       atol=1e-5)
        new = guide(t, st)
        old_cam, new_cam = st.cam[0].double().numpy(), new.cam[0].double().numpy()
        for n in np.flatnonzero(st.has_state[0].numpy()):
            np.testing.assert_allclose(
                geo.transform_to(new_cam, new.pos[0, n].double().numpy()),
                geo.transform_to(old_cam, st.pos[0, n].double().numpy()), atol=1e-4)
            if bool(st.has_vel[0, n]):  # the displacement starts where it started
                np.testing.assert_allclose(
                    (new.pos[0, n] - new.vel[0, n]).double().numpy(),
                    (st.pos[0, n] - st.vel[0, n]).double().numpy(), atol=1e-4)
