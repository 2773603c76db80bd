"""Suite-wide switches. Tests marked ``ray`` start a Ray cluster (seconds of set-up and a few hundred MB),
so the default suite skips them with that reason; they run in ``tox -e ray``, under ``pytest -m ray`` or
with ``MIC_SIM_RAY_TESTS=1`` (and skip themselves where Ray is not installed)."""

from __future__ import annotations

import os
import re

import pytest

RAY_REASON = "starts a Ray cluster: run with `tox -e ray` (or `pytest -m ray`, or MIC_SIM_RAY_TESTS=1)"


def _ray_selected(config) -> bool:
    expr = config.getoption("markexpr", default="") or ""
    return os.environ.get("MIC_SIM_RAY_TESTS") == "1" or bool(re.search(r"(?<!not )\bray\b", expr))


def pytest_collection_modifyitems(config, items):
    if _ray_selected(config):
        return
    skip = pytest.mark.skip(reason=RAY_REASON)
    for item in items:
        if item.get_closest_marker("ray") is not None:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def hml(tmp_path_factory):
    """The HumanML3D-layout fixture folder (tests/hml_fixture.py), written once per session."""
    from hml_fixture import shared_fixture

    return shared_fixture(tmp_path_factory)


@pytest.fixture
def one_thread():
    """One torch thread for the test (bit-exact training resumes need a fixed count; tiny tensors only
    contend on the shared 2-core machine); the session's count is restored afterwards."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
