"""Loading a study script (studies/<name>.py, not a package) as a module for the fast tests."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType


def load_study(script: str, module_name: str) -> ModuleType:
    """The module of studies/*script*, registered in sys.modules as *module_name*."""
    path = Path(__file__).resolve().parents[2] / "studies" / script
    spec = importlib.util.spec_from_file_location(module_name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod
