"""A short fingerprint of what an estimate reads from its sequence, kept in the result
(``input_digest``) so that a result is never taken for another file's: ``smooth
--skip-existing`` reuses a result only of the same inputs, and ``score`` / ``export
--sequence`` refuse a result made from other boxes."""

from __future__ import annotations

import hashlib

import numpy as np

#: the result key that holds it (FORMAT.md)
KEY = "input_digest"


def input_digest(seq) -> str:
    """First 16 hex digits of the SHA-256 of every array of ``seq`` (a
    :class:`~hybrid_vb.sequence.Sequence`) the estimate reads: boxes, track ids, intrinsics,
    image size, dt, camera and pedestrian height, odometry with its sigma (absent where the
    run ignores it), and the ``bottom_cut`` extra. Not the ground truth, which no estimate
    reads."""
    h = hashlib.sha256()
    parts = [("boxes", seq.boxes, np.float64), ("track_ids", seq.track_ids, np.int64),
             ("intrinsics", seq.intrinsics, np.float64),
             ("image_size", seq.image_size, np.int64), ("dt", seq.dt, np.float64),
             ("camera_height", seq.camera_height, np.float64),
             ("pedestrian_height", seq.pedestrian_height, np.float64),
             ("odometry", seq.odometry, np.float64),
             ("odometry_sigma", seq.odometry_sigma, np.float64),
             ("bottom_cut", seq.extras.get("bottom_cut"), bool)]
    for name, v, dtype in parts:
        if v is None:
            continue
        a = np.ascontiguousarray(np.asarray(v, dtype=dtype))
        h.update(f"{name}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def made_from(res, seq) -> bool | None:
    """Whether the result ``res`` was made from the inputs of ``seq`` (with its odometry, or
    without it as ``smooth --odometry off`` runs): by the result's ``input_digest``; None for
    a result written before the key (not known)."""
    v = res.extras.get(KEY)
    if v is None:
        return None
    if str(v) == input_digest(seq):
        return True
    if seq.odometry is None:
        return False
    from dataclasses import replace

    return str(v) == input_digest(replace(seq, odometry=None, odometry_sigma=None))


def check_made_from(res, seq, res_where: str, seq_where: str) -> None:
    """Raise :class:`~hybrid_vb.errors.ConfigError` (one line naming both files) when the
    result was made from other inputs than ``seq`` (:func:`made_from`)."""
    from .errors import ConfigError

    if made_from(res, seq) is False:
        raise ConfigError(f"{res_where}: was not made from {seq_where} (other boxes, camera or "
                          "odometry: its input_digest differs); give the result smooth wrote "
                          "for that file")
