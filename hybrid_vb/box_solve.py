"""One vectorised solve shared by :mod:`hybrid_vb.level` and :mod:`hybrid_vb.undistort`: the
boxes ``q`` whose image under a forward model (a rotation's, a lens's: what a camera draws of
a person whose ideal box is ``q``) equals the boxes a detector gave."""

from __future__ import annotations

import numpy as np


def invert_boxes(forward, boxes: np.ndarray, start: np.ndarray, iterations: int = 30,
                 eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """``(q, solved)``: boxes ``q (M, 4)`` with ``forward(q) == boxes (M, 4)`` (px), by Newton's
    method from ``start (M, 4)``, each box on its own (a forward-difference Jacobian of step
    ``eps`` px, the four numbers at once, vectorised over the boxes); ``forward`` maps ``(M,
    4) -> (M, 4)`` row by row. ``solved (M,)``: the box converged (residual <= 1e-6 px) to a
    proper box (``u_max > u_min``, ``v_max > v_min``); where not (a singular or non-finite
    step freezes a box; NaN input), ``q`` is whatever the iterations reached. Never raises
    for bad boxes."""
    b = np.asarray(boxes, np.float64)
    q = np.array(start, np.float64)
    ok = np.isfinite(b).all(-1) & np.isfinite(q).all(-1)
    active, eye = ok.copy(), np.eye(4)
    with np.errstate(all="ignore"):
        for _ in range(iterations):
            f = forward(q) - b
            active &= np.isfinite(f).all(-1) & ~(np.abs(f).max(-1) <= 1e-9)
            if not active.any():
                break
            J = np.empty(q.shape + (4,))
            for k in range(4):
                dq = q.copy()
                dq[:, k] += eps
                J[:, :, k] = (forward(dq) - b - f) / eps
            good = active & np.isfinite(J).all((-1, -2))
            good &= np.abs(np.linalg.det(np.where(good[:, None, None], J, eye))) > 1e-12
            q = q - np.linalg.solve(np.where(good[:, None, None], J, eye),
                                    np.where(good[:, None], f, 0.0)[:, :, None])[:, :, 0]
            active &= good
        f = forward(q) - b
        solved = ok & (np.abs(f).max(-1) <= 1e-6) & (q[:, 2] > q[:, 0]) & (q[:, 3] > q[:, 1])
    return q, solved
