"""alignenv: learning and judging inertial transfer-alignment maneuvers.

A JSBSim aircraft carries a pre-aligned *master* inertial system and a *slave*
IMU whose mounting is misaligned.  Comparing what both measure lets an
estimator find the slave's misalignment along the directions the maneuver
makes observable (Lipton 1967, "Alignment of Inertial Systems on a Moving
Base", §2.3.2 and §3.6).

Conventions (stated once, here)
-------------------------------
* **Units**: SI inside the library (m, s, rad, kg).  Conversions happen at the
  JSBSim boundary (ft, slug, lbf; see :mod:`alignenv.units`) and at the user
  boundary (deg/h, deg/sqrt(h), micro-g, ppm) with the named helpers of
  :mod:`alignenv.units`.
* **Frames**: ``i`` inertial (ECI), ``e`` Earth (ECEF), ``n`` local NED
  (geodetic latitude, as JSBSim defines its local frame), ``b``/``m`` master
  body (x forward, y right wing, z down; origin at the centre of gravity, the
  master reference point), ``s`` slave body.
* **Direction cosine matrices**: ``C_ab`` maps a vector from frame b to frame a,
  ``v_a = C_ab @ v_b``.  Variables are named ``f_b``, ``omega_ib_b``, ``C_nb``,
  ``C_ms`` so the frames can be read.
* **Quaternions** are scalar-first ``[q0, q1, q2, q3]`` and represent the same
  rotation as the DCM of the same name (``q_nb`` <-> ``C_nb``).
* **Angles** are in radians.  The headline error metric everywhere is the
  *whole angle* of a rotation (Lipton §2.4.1, eq. 2.4-15:
  ``tr R = 1 + 2 cos Phi``).
* **Randomness**: one :class:`numpy.random.Generator` is handed down from the
  caller (or the env's ``np_random``) into sim, sensors and filter.  No global
  ``np.random``, no Python ``random``: same seed, same bits.
* **Rates**: simulation, IMU, filter and agent rates must be integer multiples
  of each other; anything else is a ``ValueError`` at construction naming the
  field.

Layers (imports point downward only):

* ``envs``, ``baselines``, ``evaluation`` -- the Gymnasium envs, the reference
  policies and the evaluation tools;
* ``scenario`` -- the composition root: :class:`~alignenv.scenario.ScenarioConfig`
  and :class:`~alignenv.scenario.AlignmentRun` assemble ``sim``, ``sensors`` and
  ``estimation`` into one alignment; the layers above import it, those below do not;
* ``estimation`` > ``sensors`` > ``nav`` > ``theory`` and ``sim`` > ``nav``: the
  estimator and the sensors know nothing of the simulation, nor it of them.

Everything below ``envs`` is free of gymnasium (``tests/test_layers.py``).

Registration: the gymnasium ids (``alignenv/TransferAlign-v0`` and the others of
:data:`alignenv.envs.ENV_IDS`) are registered with string entry points, so
``import alignenv`` imports neither the env nor the simulation; when gymnasium is not
yet imported, registration waits until it is (``import alignenv`` alone does not
import gymnasium, so ``alignenv -h`` and ``import alignenv.theory`` stay light).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType

__version__ = "0.1.0"


def _register_envs() -> None:
    from alignenv.envs import register_envs

    register_envs()


class _RegisterWhenGymnasiumLoads:
    """A :data:`sys.meta_path` entry that registers the env ids right after ``gymnasium``
    finishes importing, then removes itself (a post-import hook, PEP 369's idea).

    ``import alignenv`` thus costs no gymnasium import (``alignenv -h``, the theory layer)
    while ``import alignenv; import gymnasium as gym; gym.make("alignenv/...")`` works in
    either import order.
    """

    def find_spec(self, name: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if name != "gymnasium":
            return None
        import importlib.abc
        import importlib.util

        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        loader = spec.loader

        class _Loader(importlib.abc.Loader):
            def create_module(self, spec: ModuleSpec) -> ModuleType | None:
                return loader.create_module(spec)

            def exec_module(self, module: ModuleType) -> None:
                loader.exec_module(module)
                module.__loader__ = loader
                if module.__spec__ is not None:
                    module.__spec__.loader = loader
                _register_envs()

        spec.loader = _Loader()
        return spec


if "gymnasium" in sys.modules:
    _register_envs()
elif not any(isinstance(f, _RegisterWhenGymnasiumLoads) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenGymnasiumLoads())

__all__ = ["__version__"]
