"""Fixtures of the alignenv.theory tests; the Monte Carlo helpers live in ``theory_mc``
(a uniquely named module, so that other test folders' conftest files cannot shadow it)."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """One seeded generator per test (same seed, same bits)."""
    return np.random.default_rng(19670901)
