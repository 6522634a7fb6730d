"""The README's "Bring your own data" snippet that builds a sequence.npz with ``Sequence`` and
``save_sequence`` runs as printed, and the file it writes passes ``data validate`` (the command
printed after it): the documented way to bring a non-MOT tracker's output cannot rot."""

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _snippet() -> str:
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    found = [b for b in blocks if "save_sequence(seq" in b]
    assert len(found) == 1, "README.md should hold one python block that calls save_sequence"
    assert "python -m hybrid_vb.data validate mine.npz" in readme
    return found[0]


def test_the_readme_snippet_writes_a_valid_sequence(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    (tmp_path / "snippet.py").write_text(_snippet())
    run = subprocess.run([sys.executable, "snippet.py"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "mine.npz").is_file()
    check = subprocess.run([sys.executable, "-m", "hybrid_vb.data", "validate", "mine.npz"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stdout + check.stderr
    assert check.stdout.startswith("ok mine.npz: T=3, N=2, 6 boxes"), check.stdout
