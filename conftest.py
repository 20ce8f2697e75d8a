"""pytest set-up shared by the tests and the docstring examples (not part of the package)."""

import sys

import pytest


@pytest.fixture(autouse=True)
def _close_figures():
    """Each test and docstring example closes the pyplot figures it opened."""
    yield
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close("all")
