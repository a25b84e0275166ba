"""studies/v1_excitation.py: the explained-variance share against the Gaussian conditional
variance, the lateral-force sign, the reversal count, and a tiny batched run on
TransferAlign-v1 (2 episodes, 2 s)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "studies"))
import v1_excitation as vx  # noqa: E402


def _covariance(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T + 0.1 * np.eye(n)


def test_share_is_one_minus_the_conditional_variance_ratio() -> None:
    """R2 = 1 - tr(H P_{|k} H^T) / tr(H P H^T), P_{|k} = P - P_.k P_kk^-1 P_k. (the
    covariance given the block; Gaussian conditioning), for one row and for two."""
    rng = np.random.default_rng(3)
    P = np.stack([_covariance(rng, 8) for _ in range(3)])
    blk = slice(2, 5)
    for m in (1, 2):
        H = rng.normal(size=(3, m, 8))
        got = vx.explained_share(P, H, blk)
        for i in range(3):
            Pk = P[i][:, blk]
            cond = P[i] - Pk @ np.linalg.inv(P[i][blk, blk]) @ Pk.T
            want = 1.0 - np.trace(H[i] @ cond @ H[i].T) / np.trace(H[i] @ P[i] @ H[i].T)
            np.testing.assert_allclose(got[i], want, rtol=1e-10)


def test_share_limits() -> None:
    """A block independent of the component explains nothing; a block the component is a
    function of explains all of it."""
    rng = np.random.default_rng(4)
    P = np.zeros((1, 6, 6))
    P[0, :3, :3] = _covariance(rng, 3)
    P[0, 3:, 3:] = _covariance(rng, 3)
    H = np.zeros((1, 1, 6))
    H[0, 0, :3] = rng.normal(size=3)
    np.testing.assert_allclose(vx.explained_share(P, H, slice(3, 6)), 0.0, atol=1e-15)
    np.testing.assert_allclose(vx.explained_share(P, H, slice(0, 3)), 1.0, rtol=1e-12)


def test_lateral_force_is_positive_to_the_right_of_the_track() -> None:
    v = np.array([[200.0, 0.0, 0.0], [0.0, 200.0, 0.0]])       # north, east
    f = np.array([[0.0, 5.0, -9.8], [-5.0, 0.0, -9.8]])         # east, south: both right
    np.testing.assert_allclose(vx.lateral_force(f, v), [5.0, 5.0])
    np.testing.assert_allclose(vx.lateral_force(-f, v), [-5.0, -5.0])


def test_reversals_need_both_sides_beyond_the_level() -> None:
    t = np.arange(9.0)
    bank = np.array([0, 45, 60, 20, -10, -40, -60, 25, 50])
    assert vx.reversals(bank, t) == [5.0, 8.0]
    assert vx.reversals(np.array([0, 20, -20, 25, -25.0]), t[:5]) == []


def test_tiny_run_reads_both_filters() -> None:
    s = vx.fly("baseline:s_turn", [100_000, 100_001], 2.0)
    steps = int(round(2.0 * 5)) + 1                            # the reset and 10 agent steps
    assert s["t"].shape == (steps, 2)
    for src in vx.SOURCES:
        for comp in vx.COMPONENTS:
            sig = s[f"{src}:sigma_{comp}"]
            assert np.isfinite(sig).all() and (sig > 0).all()
            assert sig[-1].max() < sig[0].min()                 # the roll-in informs both
            for b in vx.BLOCKS:
                r2 = s[f"{src}:{comp}:R2_{b}"][1:]
                assert np.all((r2 > -1e-9) & (r2 < 1 + 1e-9)) or np.isnan(r2).all()
    assert (s["turned_deg"][-1] >= 0).all() and np.isfinite(s["error_heading"]).all()
    res = vx.summary({"s_turn": s})
    assert list(res["s_turn"]["at"]) == []                      # no TIMES within 2 s
    assert "s_turn" in vx.markdown(res, [100_000, 100_001])
