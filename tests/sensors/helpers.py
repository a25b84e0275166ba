"""Shared by the station tests (test_station_batch.py, test_vibration.py): random truth
batches of the master's motion and the scenario's mounting + flexure (+ vibration) +
station + integrator pipeline for N slots."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from alignenv.nav.kinematics import IncrementIntegrator, paired_increments
from alignenv.sensors.flexure import FlexureBatch, FlexureConfig, VibrationBatch, VibrationConfig
from alignenv.sensors.mounting import MountingBatch, MountingConfig
from alignenv.sensors.station import SlaveStation

DT, SUB, K = 1.0 / 120.0, 2, 24
RTOL, ATOL = 1e-13, 1e-15


def random_truth(seed: int, k: int) -> SimpleNamespace:
    """*k* rows of random master motion (body rate, its derivative, specific force, nz)."""
    rng = np.random.default_rng(seed)
    return SimpleNamespace(omega_ib_b=rng.standard_normal((k, 3)) * 0.3,
                           omegadot_ib_b=rng.standard_normal((k, 3)),
                           f_b=rng.standard_normal((k, 3)) + [0.0, 0.0, -9.8],
                           nz=1.0 + 0.5 * rng.standard_normal(k))


def stack_truths(parts: list[SimpleNamespace]) -> SimpleNamespace:
    """One truth per slot stacked into a batch (slot axis first)."""
    return SimpleNamespace(**{f: np.stack([getattr(p, f) for p in parts])
                              for f in ("omega_ib_b", "omegadot_ib_b", "f_b", "nz")})


class Pipeline:
    """Mounting + flexure + vibration (none by default) + station + both integrators for N
    slots (what the scenario does; the vibration draws from its own stream, here a child
    of the seed)."""

    def __init__(self, n: int, flexure: FlexureConfig, vibration: VibrationConfig | None = None,
                 sub: int = SUB, lever_arm: bool = True) -> None:
        self.mount = MountingBatch(MountingConfig() if lever_arm else
                                   MountingConfig(lever_arm_m=(0.0, 0.0, 0.0)), n)
        self.flex = FlexureBatch(flexure, n, DT)
        self.vib = None if vibration is None else VibrationBatch(vibration, n, DT)
        self.station = SlaveStation(self.mount, self.flex, DT, self.vib)
        self.im = IncrementIntegrator(DT, sub, n)
        self.is_ = IncrementIntegrator(DT, sub, n)

    def reset(self, slots: list[int], seeds: list[int],
              first: SimpleNamespace | None = None) -> None:
        rngs = [np.random.default_rng(s) for s in seeds]
        self.mount.reset(slots, rngs)
        self.flex.reset(slots, rngs)
        if self.vib is not None:
            self.vib.reset(slots, [np.random.default_rng([s, 7]) for s in seeds])
        tb = first if first is not None else stack_truths([random_truth(1000 + s, 1)
                                                           for s in seeds])
        w_s, f_s = self.station.reset(slots, tb, tb.nz)
        self.im.reset(slots, tb.omega_ib_b[:, 0], tb.f_b[:, 0])
        self.is_.reset(slots, w_s, f_s)

    def step(self, tb: SimpleNamespace) -> tuple[np.ndarray, ...]:
        """The master and slave increments and the slave samples of the batch *tb*."""
        w_s, f_s = self.station.samples(tb, tb.nz)
        self.station.correct(self.is_)
        (a, b), (c, d) = paired_increments(self.im, self.is_, tb.omega_ib_b, tb.f_b, w_s, f_s)
        return a, b, c, d, w_s, f_s

    def flat(self, tb: SimpleNamespace) -> np.ndarray:
        """:meth:`step`, flattened per slot into one row."""
        out = self.step(tb)
        n = out[0].shape[0]
        return np.concatenate([x.reshape(n, -1) for x in out], axis=1)
