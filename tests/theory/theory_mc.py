"""Shared helpers for the Monte Carlo tests of alignenv.theory (imported as ``theory_mc``).

Tolerance rule used throughout: a sample mean of N i.i.d. draws X has standard
error SE = std(X) / sqrt(N).  A formula "agrees" with the simulated model when
|mean - formula| <= K_SE * SE, and is "excluded" by it when the gap exceeds
K_SE * SE.  K_SE = 4: a correct formula fails with probability about 6e-5
(normal approximation) and every test is seeded, so results are reproducible.
Angles are kept small (1e-4 to 1e-3 rad) so that the small-angle truncation of
the formulas (relative O(alpha^2) <= 1e-6) is far below the statistical
tolerance (relative 2e-3 to 1e-2).
"""

from __future__ import annotations

import numpy as np

K_SE = 4.0


def sample_stats(x: np.ndarray) -> tuple[float, float]:
    """Sample mean and its standard error."""
    x = np.asarray(x, dtype=float).reshape(-1)
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(x.size))


def assert_agrees(x: np.ndarray, expected: float, what: str = "") -> float:
    """Assert the sample mean of x agrees with *expected* within K_SE standard errors.

    Returns the z-score.
    """
    m, se = sample_stats(x)
    z = (m - expected) / se
    assert abs(z) <= K_SE, (
        f"{what}: MC mean {m:.6g} +- {se:.2g} vs formula {expected:.6g} (z={z:.1f})"
    )
    return z


def assert_excluded(x: np.ndarray, published: float, what: str = "") -> float:
    """Assert the simulated model excludes *published* (gap > K_SE standard errors)."""
    m, se = sample_stats(x)
    z = (m - published) / se
    assert abs(z) > K_SE, f"{what}: MC mean {m:.6g} +- {se:.2g} does not exclude {published:.6g}"
    return z


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact angle between (..., 3) vectors (atan2 form, precise at small angles)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_unit_perp(rng: np.random.Generator, n: np.ndarray) -> np.ndarray:
    """Unit vectors perpendicular to the (..., 3) unit vectors n at uniform azimuth."""
    r = rng.standard_normal(n.shape)
    r = r - np.sum(r * n, axis=-1, keepdims=True) * n
    return unit(r)


def on_cone(rng: np.random.Generator, n: np.ndarray, half_angle) -> np.ndarray:
    """Unit vectors on cones of half-angle *half_angle* about n, uniform azimuth (exact)."""
    p = random_unit_perp(rng, n)
    a = np.asarray(half_angle, dtype=float)[..., None]
    return np.cos(a) * n + np.sin(a) * p
