"""A command's ``main`` run in a subprocess whose files may not grow past a size limit
(``RLIMIT_FSIZE``; SIGXFSZ ignored, so a write past it fails with EFBIG as on a full disk):
how tests see a checkpoint write fail without filling a real disk."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_capped(module: str, argv, limit: int = 60000) -> subprocess.CompletedProcess:
    """``module``'s ``main(argv)`` (e.g. ``"hybrid_vb.train"``) with files capped at ``limit``
    bytes; its exit code, stdout and stderr."""
    code = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit})); "
            f"from {module} import main; sys.exit(main(sys.argv[1:]))")
    return subprocess.run([sys.executable, "-c", code, *map(str, argv)], capture_output=True,
                          text=True, cwd=ROOT, timeout=300,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin",
                               "PYTHONDONTWRITEBYTECODE": "1"})
