"""The registry of comparison rows: ``METHODS`` (name -> factory) and ``get_method(name, **overrides)``."""

from __future__ import annotations

from .base import Method
from .editing import MDMEdit, PriorMDM
from .guidance import BaselineA, BaselineB, BaselineC, BaselineD, ReAlign
from .ik import IK, IKReg
from .mic import MIC, MICNoAllocation, MICNoCoordination, MICNoRegulation, MICNoWarmStart, MICSeparate
from .noise_opt import DNO, ProgMoGen
from .unconstrained import UnconstrainedMDM
from .warm_start import WarmStartOnly

_ROWS: tuple[type[Method], ...] = (
    UnconstrainedMDM,
    MDMEdit,
    PriorMDM,
    IK,
    IKReg,
    DNO,
    ProgMoGen,
    ReAlign,
    BaselineA,
    BaselineB,
    BaselineC,
    BaselineD,
    WarmStartOnly,
    MICNoWarmStart,
    MIC,
    MICSeparate,
    MICNoRegulation,
    MICNoAllocation,
    MICNoCoordination,
)
METHODS: dict[str, type[Method]] = {cls.name: cls for cls in _ROWS}


def get_method(name: str, **overrides) -> Method:
    """A configured row; ``overrides`` are fields of the row's hyper-parameter dataclass."""
    try:
        cls = METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(METHODS)}") from None
    return cls(**overrides)


def method_metadata(name: str, **overrides) -> dict:
    """name, label, deviations, params of a row (what the report's footnotes read)."""
    return get_method(name, **overrides).metadata()
