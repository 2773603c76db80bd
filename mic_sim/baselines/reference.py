"""Per-task hyper-parameters of the reference implementations (BENCHMARK-REFERENCE §2.0, §4).

``reference_overrides(task_name, method_name) -> dict`` of hyper-parameter overrides for a row on a
task ("hsi1", "HSI-1", ... all match). ``run_method_on_task`` applies them unless the task brings
its own ``method_overrides``; explicit overrides always win.
"""

from __future__ import annotations

import re

__all__ = ["REFERENCE_OVERRIDES", "reference_overrides"]

_IK = {
    "hsi1": {"lr": 1e-2, "iters": 100},  # eval_task_hsi1_ik_config.py:163-165
    "hsi3": {"lr": 1e-2, "iters": 120, "lr_decay_at": 100},  # lr x 0.1 from 5/6 of 120
    "geo1": {"lr": 2e-2, "iters": 100},  # 1 relax epoch (no relaxation here)
    "hoi1": {"lr": 0.1, "iters": 80},  # get_lr_schedule's lr
    # hsi2: the reference defines no IK; the row's defaults (HSI-1's) are used
}
_PROGMOGEN = {
    "hsi1": {"lr": 5e-3, "iters": 50},
    "hsi2": {"lr": 5e-3, "iters": 100},
    "hsi3": {"lr": 5e-3, "iters": 50},
    "geo1": {"lr_epochs": ((20, 1e-2), (20, 5e-3), (20, 5e-3), (20, 1e-3), (20, 1e-3))},
    "hoi1": {"lr_epochs": ((30, 2e-2), (30, 2e-2), (30, 2e-3))},
}
REFERENCE_OVERRIDES: dict[str, dict[str, dict]] = {
    task: {
        **({"ik": dict(_IK[task]), "ik_reg": dict(_IK[task])} if task in _IK else {}),
        "progmogen": dict(_PROGMOGEN[task]),
    }
    for task in ("hsi1", "hsi2", "hsi3", "geo1", "hoi1")
}


def _key(name) -> str:
    return re.sub(r"[^a-z0-9]", "", str(name).lower())


def reference_overrides(task_name, method_name: str) -> dict:
    return dict(REFERENCE_OVERRIDES.get(_key(task_name), {}).get(method_name, {}))
