"""A box cut by the image's bottom border on a camera lower than the track's assumed half height
(``SmootherConfig.clipped_head``): its centre cannot be the image of a half-height point above
the camera, and that factor drives the track away (found on a held-out walk: 10 m off at frame
0); through the head (the box's top edge, the full height) it lands where the closed form
puts it."""

from dataclasses import replace

import numpy as np
import pytest

from hybrid_vb.estimator import DEFAULT_CHECKPOINT
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.smoother import SmootherConfig, WindowSmoother, clipped_bottom, head_instead

FY, CX, CY, W, H = 468.4, 640.0, 360.0, 1280, 720
K = np.array([[FY, 0.0, CX], [0.0, FY, CY], [0.0, 0.0, 1.0]])
CAM_H = 0.81  # m, the held-out walk's camera
TRUE = np.array([1.0, 0.9])  # m, camera ground frame (x forward, y left)
PERSON = 1.55  # m tall: the head in view, the feet below the image
ASSUMED_HALF = 0.85  # m: the assumed 1.7 m, before any uncut box has told the track's height


def _box():
    x, y = TRUE
    u = CX - FY * y / x
    top = CY + FY * (CAM_H - PERSON) / x
    foot = CY + FY * CAM_H / x
    assert foot > H and top > 1.0  # cut at the bottom only
    half_w = 0.5 * FY * 0.45 / x
    return np.array([u - half_w, top, u + half_w, float(H)])  # a detector clips to the image


@pytest.fixture(scope="module")
def cfg():
    _, _, calib, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    return SmootherConfig.from_dict(calib["smoother"])


def _frame0(cfg, choice):
    sm = WindowSmoother(replace(cfg, clipped_head=choice), K, CAM_H, H)
    box = _box()
    sm.add_frame(0, np.zeros(3), {0: TRUE + np.array([0.1, 0.05])}, {0: box},
                 {0: ASSUMED_HALF}, None, cam_prior_cov=np.zeros((3, 3)),
                 half_height_std={0: 0.035})
    sm.optimize()
    return sm.point(0, 0)


def test_the_rule(cfg):
    assert cfg.clipped_head == "above"  # the shipped default
    box = _box()
    assert clipped_bottom(box, H)
    assert head_instead("above", box, ASSUMED_HALF, CAM_H)
    assert not head_instead("above", box, 0.79, CAM_H)  # the half-height point below the camera
    assert not head_instead("never", box, ASSUMED_HALF, CAM_H)
    assert head_instead("nearer", box, 0.6, 0.85) and not head_instead("nearer", box, 0.6, 0.95)
    top_cut = box.copy()
    top_cut[1] = 0.0
    assert not head_instead("above", top_cut, ASSUMED_HALF, CAM_H)
    with pytest.raises(ValueError, match="clipped_head"):
        WindowSmoother(replace(cfg, clipped_head="sometimes"), K, CAM_H, H)


def test_a_cut_box_on_a_low_camera_is_held_by_its_head(cfg):
    never = _frame0(cfg, "never")
    assert np.linalg.norm(never - TRUE) > 2.0, never  # the centre through a point above the camera
    above = _frame0(cfg, "above")
    # closed form: the top edge is the head at 2 x the assumed half height, the column the
    # box's centre; one factor, two unknowns: the solve is the intersection
    box = _box()
    x = FY * (2 * ASSUMED_HALF - CAM_H) / (CY - box[1])
    y = -(0.5 * (box[0] + box[2]) - CX) * x / FY
    np.testing.assert_allclose(above, [x, y], atol=1e-3)  # to the solve's tolerance
    # ... which is the truth scaled by the assumed height's error alone (1.7 m for 1.55 m)
    np.testing.assert_allclose(above, TRUE * (2 * ASSUMED_HALF - CAM_H) / (PERSON - CAM_H),
                               atol=1e-3)
