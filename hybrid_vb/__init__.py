"""hybrid_vb: view birdification with a ViewBirdiformer network and a GTSAM smoother.

From the pedestrian boxes seen by a moving camera, recover the ground-plane trajectories of
the crowd and of the camera, with covariances. Importing the package is cheap: torch and gtsam
are only imported by the modules that need them.
"""

__version__ = "0.1.0"
