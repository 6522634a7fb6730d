"""``python -m hybrid_vb.calibration``: the command line of :mod:`hybrid_vb.calibration.cli`."""

import sys

from .cli import main

sys.exit(main())
