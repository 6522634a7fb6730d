"""hybrid_vb: view birdification with a ViewBirdiformer network and a GTSAM smoother.

From the pedestrian boxes seen by a moving camera, recover the ground-plane trajectories of
the crowd and of the camera, with covariances. Importing the package is cheap: torch and gtsam
are only imported by the modules that need them, and the names below load on first use
(PEP 562).

- :class:`OnlineEstimator`, :class:`FrameEstimate`: live use, one frame of boxes in, one
  estimate out (:mod:`hybrid_vb.stream`);
- ``python -m hybrid_vb.smooth``: whole files (:mod:`hybrid_vb.smooth`).
"""

import importlib as _importlib

__version__ = "0.1.0"

_LAZY = {"OnlineEstimator": "stream", "FrameEstimate": "stream",
         "StreamInputError": "stream", "StreamGapWarning": "stream",
         "StreamRateWarning": "stream", "StreamOdometryWarning": "stream",
         "StreamCameraWarning": "stream", "StreamCopyError": "stream"}

__all__ = ["OnlineEstimator", "FrameEstimate", "StreamInputError", "StreamGapWarning",
           "StreamRateWarning", "StreamOdometryWarning", "StreamCameraWarning",
           "StreamCopyError", "__version__"]


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'hybrid_vb' has no attribute {name!r}")
    value = getattr(_importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)  # the public names (not the module's own plumbing)
