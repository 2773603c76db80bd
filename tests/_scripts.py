"""Import a script of ``benchmarks/`` (scripts, not a package) for its tests."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def benchmark_script(name: str):
    """``benchmarks/NAME.py`` as a module."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
