"""Calibration of the check's thresholds on natural motion, and its validation.

``calibrate(train_clips, ...)``: run the check with every threshold open on real TRAIN clips and set
each threshold to a high percentile (``q``, default 99) of the natural statistic, times ``margin``,
but never below a physical floor (so a near-zero natural statistic cannot make a hair trigger).
``validate(test_clips, calibration, rng)``: the pass rate of held-out TEST clips and, on the same
clips, a corruption suite, each corruption expected to fail with its own reason(s):

  floating +0.25 m -> floating            sunk -0.10 m -> penetration
  skating (the body drifting sideways at 1 m/s, legs still stepping) -> skating
  jitter (3 cm iid noise) -> residual-exceeded | fell
  teleport (1 m horizontal jump mid-clip) -> fell | residual-exceeded
  lean (constant 25 deg forward over the toes) -> residual-exceeded | fell
  frozen (pose held 0.3 m in the air from a third of the clip on) -> floating
  hover (the motion lifted 0.15-0.3 m for 0.5-0.8 s, rising and settling in 0.1 s) -> flight
  slow-fall (lifted 0.25-0.4 m in 0.15 s, then sinking back at a constant speed over 0.6-1 s) -> flight
  long-flight (a hop of 0.7-1 s as high as a hop of half that time: under g / 4) -> flight

The three airborne corruptions lift the whole body over part of the clip only, so its mean height
(floating) stays within the natural range: only the ballistics of the airborne interval give them away.
"""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np

from mic_sim.motion import skeleton as sk
from mic_sim.sim.check import Calibration, SimulationCheck

# (statistic in diagnostics["stats"], Calibration field, floor)
TERMS = (
    ("max_body_error", "fell_error", 0.15),
    ("residual_force_p95", "residual_force", 0.10),
    ("residual_torque_p95", "residual_torque", 20.0),
    ("residual_saturation", "residual_saturation", 0.02),
    ("joint_saturation", "joint_saturation", 0.01),
    ("balance_torque", "balance_torque", 30.0),
    ("penetration", "penetration", 0.03),
    ("floating", "floating", 0.03),
    ("skating", "skating", 0.10),
    ("flight", "flight", 0.03),
)

EXPECTED = {
    "floating": {"floating"},
    "sunk": {"penetration"},
    "skating": {"skating"},
    "jitter": {"residual-exceeded", "fell"},
    "teleport": {"fell", "residual-exceeded"},
    "lean": {"residual-exceeded", "fell"},
    "frozen": {"floating"},
    "hover": {"flight"},
    "slow-fall": {"flight"},
    "long-flight": {"flight"},
}


def _lift(x: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """``x`` with every joint raised by ``dy (T,)`` metres."""
    y = x.copy()
    y[..., 1] += dy[:, None]
    return y


def _window(T: int, seconds: float, rng: np.random.Generator, fps: float) -> tuple[int, int]:
    """A window of ``seconds`` (at most half the clip) placed at random away from the clip's ends."""
    n = int(np.clip(round(seconds * fps), 3, max(3, T // 2)))
    lo, hi = T // 6, max(T // 6 + 1, T - n - T // 6)
    s = int(rng.integers(lo, hi)) if hi > lo else 0
    return s, min(T, s + n)


def _ramp(n: int) -> np.ndarray:
    """0 -> 1 over n + 1 frames, cosine-shaped (its first value 0 excluded: ``(n,)``)."""
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(1, n + 1) / n))


def open_calibration(base: Calibration | None = None) -> Calibration:
    """Every threshold infinite: the check then only reports statistics (and discrete failures)."""
    base = base or Calibration()
    return replace(base, **{f: float("inf") for _, f, _ in TERMS}, source="open")


def _facing(x: np.ndarray) -> np.ndarray:
    """Unit horizontal facing direction at frame 0 (motion coords)."""
    across = (x[0, 2] - x[0, 1]) + (x[0, 17] - x[0, 16])
    f = np.cross([0.0, 1.0, 0.0], across)
    f[1] = 0.0
    return f / max(np.linalg.norm(f), 1e-9)


def corrupt(x: np.ndarray, kind: str, rng: np.random.Generator, fps: float = sk.FPS) -> np.ndarray:
    """One corrupted copy of a natural clip ``x (T,22,3)`` (motion coords)."""
    x = np.asarray(x, dtype=np.float64).copy()
    T = len(x)
    t = np.arange(T) / fps
    if kind == "floating":
        x[..., 1] += 0.25
    elif kind == "sunk":
        x[..., 1] -= 0.10
    elif kind == "skating":
        # The whole body drifts sideways at 1 m/s while the legs keep stepping as before, so every
        # planted foot slides (sideways: a forward drift could cancel a walk's own stride).
        side = np.cross([0.0, 1.0, 0.0], _facing(x))
        x += (side * 1.0)[None, None, :] * t[:, None, None]
    elif kind == "jitter":
        x += rng.normal(0.0, 0.03, x.shape)
    elif kind == "teleport":
        k = int(rng.integers(T // 3, max(T // 3 + 1, 2 * T // 3)))
        ang = rng.uniform(0, 2 * np.pi)
        x[k:, :, 0] += np.cos(ang)
        x[k:, :, 2] += np.sin(ang)
    elif kind == "lean":
        f = _facing(x)
        axis = np.cross([0.0, 1.0, 0.0], f)  # lateral: rotating about it tips the body forward
        a = np.deg2rad(25.0)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
        # Pivot: per frame the foremost toe joint, on the floor: the body tips forward over its toes,
        # so the feet neither sink nor float while the centre of mass leaves the support.
        toes = x[:, [10, 11]]
        front = np.argmax(toes @ f, axis=1)
        pivot = toes[np.arange(T), front][:, None, :].copy()
        pivot[..., 1] = 0.0
        y = (x - pivot) @ R.T + pivot
        if np.dot(R @ [0.0, 1.0, 0.0], f) < 0:  # make sure it leans forward
            y = (x - pivot) @ R + pivot
        # Per frame, the lowest foot joint keeps its height: the feet stay on the floor as they were.
        feet = [7, 8, 10, 11]
        y[..., 1] += (x[:, feet, 1].min(axis=1) - y[:, feet, 1].min(axis=1))[:, None]
        x = y
    elif kind == "frozen":
        k = max(1, T // 3)
        x[k:] = x[k] + np.array([0.0, 0.3, 0.0])
    elif kind == "hover":
        s, e = _window(T, rng.uniform(0.5, 0.8), rng, fps)
        h, n = rng.uniform(0.15, 0.3), max(1, int(round(0.1 * fps)))
        m = min(n, (e - s) // 2)
        dy = np.zeros(T)
        dy[s:e] = h
        dy[s:s + m] = h * _ramp(n)[:m]
        dy[e - m:e] = h * _ramp(n)[:m][::-1]
        x = _lift(x, dy)
    elif kind == "slow-fall":
        s, e = _window(T, rng.uniform(0.75, 1.15), rng, fps)
        h, n = rng.uniform(0.25, 0.4), max(1, int(round(0.15 * fps)))
        dy = np.zeros(T)
        rise = h * _ramp(n)[: e - s]
        dy[s:s + len(rise)] = rise
        k = s + len(rise)
        dy[k:e] = h * (1.0 - np.arange(1, e - k + 1) / (e - k + 1))  # constant speed: no acceleration
        x = _lift(x, dy)
    elif kind == "long-flight":
        s, e = _window(T, rng.uniform(0.7, 1.0), rng, fps)
        tau = (e - s) / fps
        u = (np.arange(s, e) - s + 0.5) / (e - s)
        dy = np.zeros(T)
        dy[s:e] = 4.0 * (9.81 / 4.0) * tau ** 2 / 8.0 * u * (1.0 - u)  # apex g' tau^2 / 8, g' = g / 4
        x = _lift(x, dy)
    else:
        raise ValueError(f"unknown corruption {kind!r}")
    return x.astype(np.float32)


def _run(check: SimulationCheck, clips: list[np.ndarray], batch: int = 16):
    out = []
    order = np.argsort([len(c) for c in clips])  # similar lengths per call: less padding
    res: dict = {}
    for s in range(0, len(clips), batch):
        idx = order[s: s + batch]
        T = max(len(clips[i]) for i in idx)
        arr = np.zeros((len(idx), T, 22, 3), dtype=np.float32)
        lens = np.zeros(len(idx), dtype=np.int64)
        for b, i in enumerate(idx):
            arr[b, : len(clips[i])] = clips[i]
            arr[b, len(clips[i]):] = clips[i][-1]
            lens[b] = len(clips[i])
        for i, r in zip(idx, check(arr, lens)):
            res[int(i)] = r
    for i in range(len(clips)):
        out.append(res[i])
    return out


def collect_stats(clips: list[np.ndarray], base: Calibration | None = None, **check_kw) -> dict:
    """Per-clip statistics of the check with open thresholds: {stat: (n,) array} + reasons."""
    check = SimulationCheck(calibration=open_calibration(base), **check_kw)
    results = _run(check, clips)
    stats = {name: np.array([r.diagnostics.get("stats", {}).get(name, np.nan) for r in results])
             for name, _, _ in TERMS}
    stats["reason"] = np.array([r.reason for r in results])
    return stats


def calibrate(train_clips: list[np.ndarray], q: float = 99.0, margin: float = 1.1,
              base: Calibration | None = None, **check_kw) -> tuple[Calibration, dict]:
    """Thresholds from natural TRAIN clips: max(floor, margin * q-th percentile) per term."""
    stats = collect_stats(train_clips, base, **check_kw)
    values = {}
    for name, fld, floor in TERMS:
        v = stats[name][np.isfinite(stats[name])]
        default = getattr(Calibration(), fld)
        values[fld] = float(max(floor, margin * np.percentile(v, q))) if v.size else default
    source = f"train p{q:g} x {margin:g} on {len(train_clips)} clips"
    cal = replace(base or Calibration(), **values, source=source)
    return cal, stats


def validate(test_clips: list[np.ndarray], cal: Calibration, rng: np.random.Generator, **check_kw) -> dict:
    """Pass rate on natural TEST clips and rejection / right-reason rates of each corruption."""
    check = SimulationCheck(calibration=cal, **check_kw)
    natural = _run(check, test_clips)
    out = {"natural": {"n": len(natural), "pass_rate": float(np.mean([r.passed for r in natural])),
                       "reasons": _count([r.reason for r in natural]),
                       "scores": [r.score for r in natural]},
           "corruptions": {}}
    nat_ok = np.array([r.passed for r in natural])
    for kind, expected in EXPECTED.items():
        bad = [corrupt(c, kind, rng) for c in test_clips]
        res = _run(check, bad)
        reasons = [r.reason for r in res]
        right = np.array([r in expected for r in reasons])
        out["corruptions"][kind] = {
            "n": len(res),
            "reject_rate": float(np.mean([not r.passed for r in res])),
            "right_reason_rate": float(right.mean()),
            # among the clips whose natural version passed (a clip failing already keeps its reason)
            "right_reason_rate_natural_ok": float(right[nat_ok].mean()) if nat_ok.any() else float("nan"),
            "per_clip_reasons": reasons,
            "expected": sorted(expected),
            "reasons": _count(reasons),
            "scores": [r.score for r in res],
        }
    out["calibration"] = asdict(cal)
    return out


def _count(reasons) -> dict:
    u, c = np.unique(np.asarray(reasons), return_counts=True)
    return {str(a): int(b) for a, b in sorted(zip(u, c), key=lambda p: -p[1])}
