"""The docs: the site builds strict (every page in the nav, every link and anchor resolves,
the Python API renders from the docstrings), the README's links resolve, and the how-to pages
stay short enough to read."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _nav_pages(nav):
    for item in nav:
        for value in item.values():
            if isinstance(value, list):
                yield from _nav_pages(value)
            else:
                yield value


def _mkdocs_config():
    # mkdocs.yml has no Python tags: the safe loader reads it
    return yaml.safe_load((REPO / "mkdocs.yml").read_text())


def test_the_site_builds_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                          str(tmp_path / "site")], cwd=REPO, capture_output=True, text=True,
                         env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "WARNING" not in out.stderr
    api = (tmp_path / "site" / "reference" / "python" / "index.html").read_text()
    # the API page is the docstrings: a config field's attribute docstring is on it
    assert "The switching gain." in api and "RobustImpedanceController" in api
    keys = (tmp_path / "site" / "reference" / "scenario" / "index.html").read_text()
    assert "controller.ismc.d_max" in keys


def test_every_docs_page_is_in_the_nav():
    nav = set(_nav_pages(_mkdocs_config()["nav"]))
    pages = {str(p.relative_to(REPO / "docs")) for p in (REPO / "docs").rglob("*.md")}
    assert pages == nav, f"not in the nav: {pages - nav}; in the nav, missing: {nav - pages}"


def test_the_readmes_links_resolve():
    text = (REPO / "README.md").read_text()
    links = [link for link in LINK.findall(text) if not re.match(r"[a-z]+://", link)]
    assert len(links) > 20
    for link in links:
        path, _, anchor = link.partition("#")
        target = REPO / path
        assert target.exists(), f"README.md links to {link}: no such file"
        if anchor:
            headings = [re.sub(r"[^a-z0-9 _-]", "", h.lower()).strip().replace(" ", "-")
                        for h in re.findall(r"^#+ (.*)$", target.read_text(), re.M)]
            assert anchor in headings, f"README.md links to {link}: no such heading"


def test_the_how_to_pages_are_short():
    """A how-to page keeps the commands, what to expect and the current figures; dated runs
    and what was tried go to the measurements page (about 150 lines at most)."""
    nav = _mkdocs_config()["nav"]
    how_to = next(item["How-to"] for item in nav if "How-to" in item)
    long = {p: n for p in _nav_pages(how_to)
            if (n := len((REPO / "docs" / p).read_text().splitlines())) > 160}
    assert not long, f"how-to pages longer than about 150 lines: {long}"
