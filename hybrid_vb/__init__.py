"""hybrid_vb: view birdification with a ViewBirdiformer network and a GTSAM smoother.

From the pedestrian boxes seen by a moving camera, recover the ground-plane trajectories of
the crowd and of the camera, with covariances. Importing the package is cheap: torch and gtsam
are only imported by the modules that need them, and the names below load on first use
(PEP 562).

- :class:`OnlineEstimator`, :class:`FrameEstimate`: live use, one frame of boxes in, one
  estimate out (:mod:`hybrid_vb.stream`);
- :class:`Estimator` (``Estimator().run(seq, "rollout", refine=True, estimate="batch")``:
  what ``python -m hybrid_vb.smooth`` does for one file), :func:`load_sequence`,
  :func:`save_sequence`, :func:`load_result`, :func:`save_result`, :class:`Sequence`,
  :class:`Result`: whole files (:mod:`hybrid_vb.estimator`, :mod:`hybrid_vb.sequence`);
- :func:`plot_result`, :func:`animate_result`: a result as a PNG or an animated GIF.
"""

import importlib as _importlib

__version__ = "0.1.0"

_LAZY = {"OnlineEstimator": "stream", "FrameEstimate": "stream",
         "StreamInputError": "stream", "StreamGapWarning": "stream",
         "StreamRateWarning": "stream", "StreamOdometryWarning": "stream",
         "StreamCameraWarning": "stream", "StreamCopyError": "stream",
         "Estimator": "estimator", "Sequence": "sequence", "Result": "sequence",
         "load_sequence": "sequence", "save_sequence": "sequence", "load_result": "sequence",
         "save_result": "sequence", "plot_result": "plots", "animate_result": "animate"}

__all__ = ["OnlineEstimator", "FrameEstimate", "StreamInputError", "StreamGapWarning",
           "StreamRateWarning", "StreamOdometryWarning", "StreamCameraWarning",
           "StreamCopyError", "Estimator", "Sequence", "Result", "load_sequence",
           "save_sequence", "load_result", "save_result", "plot_result", "animate_result",
           "__version__"]


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'hybrid_vb' has no attribute {name!r}")
    value = getattr(_importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)  # the public names (not the module's own plumbing)
