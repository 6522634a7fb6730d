"""The shipped models are the ones their numbers were measured with: every checkpoint file
matches its line of ``hybrid_vb/checkpoints/SHA256SUMS`` (``sha256sum -c`` format), and no
checkpoint ships without one. A model retrained or recalibrated must update the file, and
with it the numbers that cite it."""

import hashlib
from pathlib import Path

CK = Path(__file__).resolve().parents[1] / "hybrid_vb" / "checkpoints"


def _sums() -> dict[str, str]:
    out = {}
    for line in (CK / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split(maxsplit=1)
        out[name.lstrip("*")] = digest
    return out


def test_every_shipped_checkpoint_matches_its_sha256():
    sums = _sums()
    shipped = sorted(p.name for p in CK.glob("*.pt"))
    assert sorted(sums) == shipped
    for name in shipped:
        assert hashlib.sha256((CK / name).read_bytes()).hexdigest() == sums[name], name


def test_the_sums_ship_with_the_package():
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert '"checkpoints/SHA256SUMS"' in text
