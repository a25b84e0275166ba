"""The import direction of the layers (``alignenv.__init__``'s docstring, issue 14 "Layout").

The lower layers import only themselves, the layers below them (:data:`BELOW`) and the
shared base modules: ``estimation > sensors > nav > theory`` and ``sim > nav``, so the
estimator and the sensors know nothing of the simulation.  None of them imports the
composition root (:mod:`alignenv.scenario`, which assembles sim + sensors + filter), and
neither they nor it import the envs, the baselines, the evaluation or gymnasium.
Checked statically from every module's ``import`` statements (function-level ones
included), so a lazy import cannot slip through.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import alignenv

PKG = Path(alignenv.__file__).resolve().parent

#: The lower layers and what each may import besides itself and :data:`BASE`.
BELOW = {
    "theory": set(),
    "nav": {"theory"},
    "sim": {"nav", "theory"},
    "sensors": {"nav", "theory"},
    "estimation": {"sensors", "nav", "theory"},
    # the composition root: assembles sim + sensors + filter, below the envs
    "scenario": {"estimation", "sensors", "sim", "nav", "theory"},
}
LOWER = tuple(BELOW)
#: Shared modules at the top of the package that every layer may use.
BASE = {"alignenv", "alignenv.errors", "alignenv.units", "alignenv.outputs", "alignenv.batching"}
#: Third-party packages no lower layer imports (jsbsim: only sim talks to JSBSim).
FORBIDDEN_THIRD_PARTY = {"gymnasium", "stable_baselines3", "torch"}
#: Modules exempt from the rules (none: ``alignenv fly`` drives a whole episode, so it lives
#: with the evaluation commands in ``evaluation/fly.py``, not in sim/).
EXEMPT: set[str] = set()


def _module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every module *path* imports (absolute names; ``from pkg import name`` also yields
    ``pkg.name``, which is the submodule when *name* is one)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def _layer(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "alignenv" or len(parts) < 2:
        return None
    return parts[1]


def _is_module(name: str) -> bool:
    rel = Path(*name.split(".")[1:])
    return (PKG / rel).with_suffix(".py").exists() or (PKG / rel / "__init__.py").exists()


def _lower_modules() -> list[Path]:
    return sorted(p for layer in LOWER for p in (PKG / layer).rglob("*.py"))


def test_the_layers_exist() -> None:
    assert all((PKG / layer / "__init__.py").exists() for layer in LOWER)
    assert not (PKG / "estimation" / "pipeline.py").exists()  # moved to scenario/run.py


@pytest.mark.parametrize("path", _lower_modules(), ids=lambda p: _module_name(p))
def test_lower_layers_import_only_downward(path: Path) -> None:
    name = _module_name(path)
    if name in EXEMPT:
        pytest.skip(f"{name}: known exception (see EXEMPT)")
    own = _layer(name)
    allowed = BELOW[own] | {own}
    bad = []
    for imp in sorted(_imports(path)):
        top = imp.split(".")[0]
        if top in FORBIDDEN_THIRD_PARTY or (top == "jsbsim" and own != "sim"):
            bad.append(imp)
        elif top == "alignenv" and _is_module(imp) and imp not in BASE \
                and _layer(imp) not in allowed:
            bad.append(imp)
    assert not bad, f"{name} imports {bad}; layer {own!r} may import {sorted(allowed)}"


def test_the_checker_sees_relative_and_lazy_imports() -> None:
    """The parser itself: a relative import resolves, a function-level import counts."""
    assert "alignenv.nav.kinematics" in _imports(PKG / "estimation" / "filter.py")
    master = _imports(PKG / "sensors" / "master.py")  # from .imu import Imu
    assert {"alignenv.sensors.imu", "alignenv.sensors.model"} <= master
    # lazy, in main()
    assert "alignenv.evaluation.runner" in _imports(PKG / "evaluation" / "fly.py")


def test_import_alignenv_estimation_loads_no_simulation_and_no_gymnasium() -> None:
    code = ("import sys, alignenv.estimation, alignenv.estimation.filter; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('jsbsim', 'gymnasium') or m.startswith(('alignenv.sim', 'alignenv.scenario', "
            "'alignenv.envs', 'alignenv.evaluation', 'alignenv.baselines'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    assert out.strip() == "[]"
