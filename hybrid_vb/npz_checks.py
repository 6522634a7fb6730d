"""The one-line checks of an ``.npz`` file's arrays (:class:`_Checker`): each failure raises
:class:`~hybrid_vb.errors.FormatError` naming the file, the key and, where it applies, the
frame and track (:mod:`hybrid_vb.sequence` validates both file kinds with it)."""

from __future__ import annotations

import numpy as np

from .errors import FormatError


class _Checker:
    """Small helpers that raise one-line FormatErrors naming the file and key."""

    def __init__(self, where: str, arrays: dict[str, np.ndarray]):
        self.where = where
        self.a = arrays

    def fail(self, key: str, msg: str):
        raise FormatError(f"{self.where}: key '{key}': {msg}")

    def other_format(self, fmt: str, what: str) -> None:
        """Name the mix-up when the file's ``format`` tag is ``fmt``, the other file kind's
        (before any missing key is reported: a result has no ``dt``, a sequence no
        ``camera``)."""
        v = self.a.get("format")
        if v is not None and v.shape == () and v.dtype.kind in "US" and self.string(
                "format") == fmt:
            raise FormatError(f"{self.where}: this is {what}")

    def require(self, keys):
        for k in keys:
            if k not in self.a:
                raise FormatError(f"{self.where}: missing required key '{k}'")

    def string(self, key: str) -> str:
        v = self.a[key]
        if v.shape != () or v.dtype.kind not in "US":
            self.fail(key, f"expected a string scalar, got dtype {v.dtype} shape {v.shape}")
        s = v.item()
        return s.decode("utf-8", "replace") if isinstance(s, bytes) else str(s)

    def real(self, key: str, shape: tuple | None = None) -> np.ndarray:
        v = self.a[key]
        if v.dtype.kind not in "fiu":
            self.fail(key, f"expected a real number dtype, got {v.dtype}")
        if shape is not None and v.shape != shape:
            self.fail(key, f"expected shape {_fmt_shape(shape)}, got {_fmt_shape(v.shape)}")
        return v.astype(np.float64, copy=False)

    def integer(self, key: str, shape: tuple | None = None) -> np.ndarray:
        v = self.a[key]
        if v.dtype.kind not in "iu":
            self.fail(key, f"expected an integer dtype, got {v.dtype}")
        if shape is not None and v.shape != shape:
            self.fail(key, f"expected shape {_fmt_shape(shape)}, got {_fmt_shape(v.shape)}")
        big = v > np.iinfo(np.int64).max if v.dtype == np.uint64 else np.zeros(v.shape, bool)
        if big.any():  # astype would wrap them round to negative numbers
            idx = np.argwhere(big)[0]
            self.fail(key, f"value {v[tuple(idx)]} (index {', '.join(map(str, idx))}) is "
                      "beyond the int64 range (at most 2^63 - 1)")
        return v.astype(np.int64, copy=False)

    def finite_scalar(self, key: str, positive: bool = True) -> float:
        v = float(self.real(key, ()))
        if not np.isfinite(v):
            self.fail(key, f"must be finite, got {v}")
        if positive and v <= 0:
            self.fail(key, f"must be > 0, got {v}")
        return v

    def all_finite(self, key: str, v: np.ndarray, index_names=("frame",)):
        bad = ~np.isfinite(v)
        if bad.any():
            idx = np.argwhere(bad)[0]
            self.fail(key, f"non-finite value {v[tuple(idx)]} at {_where(idx, index_names)}")


def _fmt_shape(shape) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _where(idx, names) -> str:
    parts = [f"{n} {int(i)}" for n, i in zip(names, idx)]
    return ", ".join(parts) if parts else "index " + str(tuple(int(i) for i in idx))
