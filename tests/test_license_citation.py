"""The licence and the citation file agree with the package's metadata (pyproject.toml and
``hybrid_vb.__version__``): a release that bumps one and not the others fails here."""

import re
from pathlib import Path

import hybrid_vb

ROOT = Path(__file__).resolve().parents[1]


def _field(file: str, name: str, sep: str) -> str:
    """A top-level ``name`` of ``file`` (``name: value`` in the .cff, ``name = "value"`` in
    pyproject.toml's [project], the first such line; tomllib is Python 3.11+ only)."""
    text = (ROOT / file).read_text()
    m = re.search(rf"^{name}\s*{sep}\s*(.+)$", text, flags=re.M)
    assert m, f"{file} has no top-level {name}"
    return m.group(1).strip().strip('"')


def test_versions_agree():
    assert (_field("pyproject.toml", "version", "=") == hybrid_vb.__version__
            == _field("CITATION.cff", "version", ":"))


def test_licence_file_is_the_declared_licence():
    assert _field("pyproject.toml", "license", "=") == _field("CITATION.cff", "license", ":") \
        == "MIT"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert "Permission is hereby granted, free of charge" in text
    assert "hybrid_vb developers" in text


def test_citation_file_cites_the_paper():
    text = (ROOT / "CITATION.cff").read_text()
    assert text.startswith("cff-version: 1.2.0")
    assert "preferred-citation:" in text and "ViewBirdiformer" in text
