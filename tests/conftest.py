"""Shared helpers: scenarios written inline, as a user would write them."""
import sys
from pathlib import Path

import numpy as np
import pytest

from drake_imp.sim.scenario import load_experiment

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tools"))         # the headless-browser client (tools/browser.py)
OCTAGON = [-7 * np.pi / 8] + [np.pi / 4] * 7


def scenario(text: str = "", case: str | None = None, **kw):
    """The Scenario of ``case`` (the first when None) of an inline experiment."""
    exp = load_experiment(text=text or "{}", **kw)
    return exp.cases[case or next(iter(exp.cases))]


@pytest.fixture
def repo() -> Path:
    return REPO


def pytest_collection_modifyitems(config, items):
    """On several workers (pytest-xdist, make test), the long runs (marked slow) first, so
    that none of them starts last and holds the suite up alone."""
    if getattr(config.option, "numprocesses", None):
        items.sort(key=lambda item: 0 if item.get_closest_marker("slow") else 1)
