"""ETH/UCY trajectories, ego-view rendering, noise models, splits and the dataset CLI.

This package never imports the model (torch) or gtsam.
"""

from .eth_ucy import HELD_OUT_SCENES, SCENES, TRAIN_SCENES, load_scene
from .render import CONDITIONS, CameraConfig, RenderConfig, render_scene
from .splits import PARTS, SPLITS, cross_train_scenes, part_interval
from .states import image_states

__all__ = ["HELD_OUT_SCENES", "SCENES", "TRAIN_SCENES", "load_scene", "CONDITIONS",
           "CameraConfig", "RenderConfig", "render_scene", "PARTS", "SPLITS",
           "cross_train_scenes", "part_interval", "image_states"]
