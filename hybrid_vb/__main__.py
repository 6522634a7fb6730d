"""``python -m hybrid_vb [COMMAND ARGS...]``: which command does what, or run one
(``python -m hybrid_vb smooth FILE`` = ``python -m hybrid_vb.smooth FILE``)."""

from __future__ import annotations

import importlib
import sys
import textwrap

from . import __version__

#: name -> (module:function, what it does): every command line of the package, in the order
#: a user meets them
COMMANDS = {
    "smooth": ("hybrid_vb.smooth:main", "the main job: sequence files in, result files "
               "(camera and tracks on the ground, with covariances) out"),
    "export": ("hybrid_vb.export:main", "a result as CSV tracks and a TUM camera trajectory"),
    "animate": ("hybrid_vb.animate:main", "a result frame by frame as an animated GIF: the "
                "camera's boxes beside the bird's-eye view, with 2-sigma ellipses"),
    "score": ("hybrid_vb.score:main", "pooled metrics of written results against their "
              "sequences' ground truth"),
    "data": ("hybrid_vb.data.cli:main", "sequence files: build from ETH/UCY, import-mot, "
             "export-mot, add-odometry, check-camera, validate, upsample, stats"),
    "train": ("hybrid_vb.train:main", "train a network (CPU; a GPU with --device cuda)"),
    "calibration": ("hybrid_vb.calibration.cli:main", "fit a checkpoint's smoother noise on "
                    "its val part"),
    "evaluate": ("hybrid_vb.evaluate:main", "the paper's Table I and the refine-off / "
                 "refine-on table"),
    "bench": ("hybrid_vb.bench:main", "latency, throughput and memory on this machine"),
}


def usage() -> str:
    lines = [f"hybrid_vb {__version__}: view birdification, the camera and the crowd on the "
             "ground from a moving camera's pedestrian boxes", "",
             "usage: python -m hybrid_vb COMMAND [ARGS...]   (COMMAND --help for its options)",
             "", "commands (each also python -m hybrid_vb.COMMAND, and installed as "
             "hybrid-vb-COMMAND):"]
    for name, (_, what) in COMMANDS.items():
        lines += textwrap.wrap(what, 96, initial_indent=f"  {name:<12} ",
                               subsequent_indent=" " * 15, break_on_hyphens=False)
    lines += ["", "live use from Python: from hybrid_vb import OnlineEstimator "
              "(README, 'Live use')"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    if argv[0] in ("-V", "--version"):
        print(f"hybrid_vb {__version__}")
        return 0
    if argv[0] not in COMMANDS:
        print(f"error: unknown command {argv[0]!r}; one of {', '.join(COMMANDS)} "
              "(python -m hybrid_vb --help)", file=sys.stderr)
        return 2
    module, func = COMMANDS[argv[0]][0].split(":")
    rc = getattr(importlib.import_module(module), func)(argv[1:])
    return 0 if rc is None else int(rc)


if __name__ == "__main__":
    sys.exit(main())
