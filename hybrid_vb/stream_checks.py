"""What :class:`~hybrid_vb.stream.OnlineEstimator` refuses or warns of beyond a malformed
argument:

- an estimator pickled or copied, refused (:class:`StreamCopyError`, :func:`refuse_copy`).
"""

from __future__ import annotations

from .errors import HybridVBError


class StreamCopyError(HybridVBError, TypeError):
    """An :class:`~hybrid_vb.stream.OnlineEstimator` cannot be pickled or copied (a
    ``TypeError``, as ``pickle`` raises for what it cannot pickle)."""


def refuse_copy(est):
    """``OnlineEstimator.__reduce__``: pickling, ``copy.copy`` and ``copy.deepcopy`` refused in
    one line."""
    raise StreamCopyError(f"an {type(est).__name__} cannot be pickled or copied (its GTSAM "
                          "graph holds Python callbacks); to start over call reset(), or build "
                          "a new estimator (sharing the loaded one: estimator=...)")
