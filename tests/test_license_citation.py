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


def _cff() -> dict:
    """CITATION.cff as a mapping: PyYAML where it is installed (ray and evo bring it), else
    the top-level ``key: value`` lines, enough for the fields checked here."""
    text = (ROOT / "CITATION.cff").read_text()
    try:
        import yaml
    except ImportError:
        return {m.group(1): m.group(2).strip().strip('"')
                for m in re.finditer(r"^([A-Za-z-]+):[ \t]*(.*)$", text, flags=re.M)}
    return yaml.safe_load(text)


def _readme_software_entry() -> str:
    m = re.search(r"@software\{hybrid_vb,(.*?)\n\}", (ROOT / "README.md").read_text(), flags=re.S)
    assert m, "README.md has no @software{hybrid_vb, ...} entry"
    return m.group(1)


def test_citation_file_cites_the_software_and_references_the_paper():
    text = (ROOT / "CITATION.cff").read_text()
    assert text.startswith("cff-version: 1.2.0")
    # GitHub's "Cite this repository" shows preferred-citation when there is one: the software
    # itself (the README's @software entry) is what it should show, the papers are references
    assert "preferred-citation:" not in text
    cff = _cff()
    assert cff["type"] == "software"
    if isinstance(cff.get("references"), list):
        assert any("ViewBirdiformer" in r["title"] for r in cff["references"])
    else:
        assert "references:" in text and "ViewBirdiformer" in text


def test_citation_file_matches_the_readme_and_pyproject():
    cff = _cff()
    entry = _readme_software_entry()
    version = re.search(r"version\s*=\s*\{([^}]*)\}", entry).group(1)
    year = re.search(r"year\s*=\s*\{([^}]*)\}", entry).group(1)
    assert str(cff["version"]) == version == _field("pyproject.toml", "version", "=")
    assert str(cff["date-released"])[:4] == year
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", str(cff["date-released"]))
