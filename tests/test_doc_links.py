"""Every relative link in the README, scripts/README.md and docs/ points at a file or folder
that exists (a moved file breaks the page a newcomer reads first; web links and anchors are not
checked), and scripts/README.md lists every script."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "scripts" / "README.md",
         *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _relative_links(page: Path) -> list[str]:
    out = []
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        out.append(target.split("#", 1)[0])
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    missing = [t for t in _relative_links(page) if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)}: links to missing {missing}"


def test_the_check_sees_links():
    assert "LICENSE" in _relative_links(ROOT / "README.md")


def test_every_script_is_in_the_scripts_index():
    index = (ROOT / "scripts" / "README.md").read_text()
    listed = set(re.findall(r"^\| `([^`]+)` \|", index, flags=re.M))
    files = {p.name for p in (ROOT / "scripts").iterdir() if p.suffix in (".py", ".sh")}
    assert files - listed == set(), "scripts/README.md does not list these"
    assert listed - files == set(), "scripts/README.md lists scripts that do not exist"
