"""The benchmark tasks HSI-1, HSI-2, HSI-3, GEO-1, HOI-1 (spec BENCHMARK-REFERENCE §2; paper Sec. 4).

A :class:`Task` gives ``samples(n, seed) -> list[TaskSample]`` (prompt, length, per-sample seed,
targets, constraints, scene) and the batched evaluations ``c_err``, ``success``, ``relax`` and
``passes`` (simulation check in the task's scene AND task success on the tracked motion). Every
method sees the same prompts, lengths, targets and seeds for a given ``(n, seed)``.

Prompts, lengths and HSI-1 targets come from a small frozen JSON shipped in ``task_data/`` (made by
``mic-sim tasks freeze --data DATA_DIR`` from the test split), so the benchmark runs without the
dataset; ``load_task_data(data_dir=...)`` rebuilds them live from a dataset instead.

Per-sample constraints (the task definition, shared by all methods): the task objective, its success
check as a criterion (surrogate = the objective), and the foot-skating criterion (surrogate = a soft
skating loss); ``samples(..., simulation=True)`` adds the simulation check as a criterion.

Scene policies (for the simulation check; built lazily with ``mic_sim.sim.scenes``):

- HSI-2: a bar of radius 3 cm, 3 m long, at height ``BAR_HEIGHT`` = 1.0 m, centred on the evaluated
  motion's pelvis (x, z) at frame L//2 and laid across its direction of travel there (pelvis
  displacement over frames L//2 +- 5; the whole-clip displacement, then the hip axis, as fallbacks).
  So the body must actually pass under it: a motion that crouches in place stands in the bar at
  frames 0 and L-1.
- HSI-3: the area |x| < 1, |z| < 1 (leaving it is judged on the simulated body).
- GEO-1: a physical wall ``WALL_OFFSET`` (5 cm) behind the target plane, on the far side from the
  first-frame pelvis; it does not stop the left hand (the touching hand: its depth is the task's C.Err).
- HOI-1: a 1 kg object on a support at p0, grasped by the left hand, to be delivered within 10 cm of p1.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..constraints import (
    AreaConstraint,
    BarClearance,
    CompositeObjective,
    Constraint,
    FootSkatingCriterion,
    KeyframeHeight,
    KeyframePositions,
    ObjectiveConstraint,
    OverheadBarrier,
    PlaneConstraint,
    SimulationCheckCriterion,
    SoftFootSkating,
    SuccessCriterion,
    as_joints_batch,
    as_lengths,
    relax_plane_goal,
    relax_segment_goal,
    travel_direction,
)
from ..errors import UserError
from ..motion.skeleton import HEAD, MAX_FRAMES, PELVIS

TASK_DATA_DIR = Path(__file__).resolve().parent / "task_data"
TASK_DATA_FILE = TASK_DATA_DIR / "tasks.json"
TASK_DATA_VERSION = 1
FREEZE_SEED = 2607  # fixed seed of the prompt / clip draw (arXiv 2607.01990)
HSI1_FULL = 544  # ProgMoGen: floor(512 / 32) + 1 = 17 batches of 32
HSI1_DEFAULT = 128
OPEN_SET_N = 32
OPEN_SET_POOL = 128
OPEN_SET_MIN_LENGTH = 60
TOL = 0.05  # m, success threshold of every task
WALL_OFFSET = TOL  # GEO-1: the solid wall behind the wrist's target plane (see GEO1.scene_spec)
BAR_HEIGHT = 1.0
BAR_LENGTH = 3.0
BAR_RADIUS = 0.03
OBJECT_MASS = 1.0
OBJECT_TOLERANCE = 0.10
WALK_RE = re.compile(r"\b(walk|walks|walking|walked|strolls?|strolling|march(es|ing)?|jogs?|jogging)\b", re.I)

# HOI-1: the reference's 8 prompts, (p0, p1) and 4 lengths each (§2.5); sample i uses row i mod 8 and
# length column i // 8.
HOI1_ROWS = (
    ("a man picks something up, then puts it back.", (0, 0.5, 0.2), (1, 0.5, 0.2), (196, 196, 196, 120)),
    (
        "a person picks an object from a table and move it to another table.",
        (0, 0.5, 0.2),
        (2, 0.5, 0.2),
        (196, 176, 152, 100),
    ),
    (
        "a person moves an object from a place to another place.",
        (0, 0.5, 0.2),
        (3, 0.5, 0.2),
        (120, 88, 140, 196),
    ),
    (
        "a man picks something up puts it to another place while walking.",
        (0, 0.5, 0.2),
        (5, 0.5, 0.2),
        (196, 88, 196, 140),
    ),
    (
        "a man picks something up, then walk and puts it back.",
        (0, 0.2, 0.2),
        (1, 0.5, 0.2),
        (196, 84, 184, 176),
    ),
    (
        "a person picks an object from a table, and then walk and move it to another table.",
        (0, 0.5, 0.2),
        (2, 0.2, 0.2),
        (172, 148, 144, 196),
    ),
    (
        "a person moves an object from a place to another place while walking.",
        (0, 0.5, 0.2),
        (3, 0.8, 0.2),
        (144, 196, 196, 132),
    ),
    (
        "a person picks an object, and carry it to another place.",
        (0, 0.8, 0.2),
        (4, 0.5, 0.2),
        (140, 184, 192, 152),
    ),
)


# --------------------------------------------------------------------------------------------------
# frozen task data
# --------------------------------------------------------------------------------------------------


def freeze_task_data(
    data_dir: str | os.PathLike, seed: int = FREEZE_SEED, n_hsi1: int = HSI1_FULL, n_open: int = OPEN_SET_POOL
) -> dict:
    """Draw the task definitions from the test split of ``data_dir`` (deterministic for ``seed``).

    HSI-1: ``n_hsi1`` test clips (distinct while there are enough), one caption each, L = min(F, 196),
    targets = head height of the clip at frames 0, L//2, L-1. Open set: ``n_open`` distinct
    walking-type test clips with L >= 60, one walking caption each, their lengths.
    """
    from ..data.dataset import MotionDataset

    ds = MotionDataset(data_dir, "test")
    if len(ds) == 0:
        raise UserError(f"{data_dir}: its test split is empty; the tasks are drawn from the test split")
    rng = np.random.default_rng(seed)
    hsi1 = []
    order = np.concatenate([rng.permutation(len(ds)) for _ in range(-(-n_hsi1 // len(ds)))])[:n_hsi1]
    for k in order:
        clip = ds[int(k)]
        length = int(min(clip.length, MAX_FRAMES))
        head = clip.joints[:length, HEAD, 1]
        hsi1.append(
            {
                "id": clip.id,
                "caption": str(rng.choice(clip.captions)),
                "length": length,
                "targets": [
                    round(float(head[0]), 5),
                    round(float(head[length // 2]), 5),
                    round(float(head[length - 1]), 5),
                ],
            }
        )
    walking = [
        k
        for k in range(len(ds))
        if ds.lengths[k] >= OPEN_SET_MIN_LENGTH and any(WALK_RE.search(c) for c in ds.captions[k])
    ]
    if len(walking) < OPEN_SET_N:
        raise UserError(
            f"{data_dir}: the open-set tasks need {OPEN_SET_N} walking-type test clips (a caption that "
            f"walks, runs, jogs ...) of at least {OPEN_SET_MIN_LENGTH} frames; its test split has "
            f"{len(walking)}"
        )
    pick = rng.permutation(walking)[:n_open]
    open_set = []
    for k in pick:
        clip = ds[int(k)]
        length = int(min(clip.length, MAX_FRAMES))
        caps = [c for c in clip.captions if WALK_RE.search(c)]
        pel = clip.joints[[0, length // 2, length - 1], PELVIS][:, [0, 2]]
        open_set.append(
            {
                "id": clip.id,
                "caption": str(rng.choice(caps)),
                "length": length,
                "pelvis_xz": np.round(pel, 4).tolist(),
            }
        )
    return {
        "version": TASK_DATA_VERSION,
        "seed": int(seed),
        "data": Path(data_dir).name,
        "test_clips": len(ds),
        "test_fingerprint": test_fingerprint(ds),
        "hsi1": hsi1,
        "open_set": open_set,
    }


def test_fingerprint(ds) -> str:
    """sha1 over the test split's clip ids and lengths: tells which dataset a frozen file came from."""
    import hashlib

    h = hashlib.sha1()
    for cid, n in zip(ds.ids, ds.lengths):
        h.update(f"{cid}:{int(n)};".encode())
    return h.hexdigest()


def write_task_data(data: dict, path: str | os.PathLike = TASK_DATA_FILE) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # one row per line: small and diff-friendly
    head = {k: v for k, v in data.items() if k not in ("hsi1", "open_set")}
    lines = ["{"] + [f" {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()]
    for key in ("hsi1", "open_set"):
        rows = ",\n".join("  " + json.dumps(r, separators=(",", ":")) for r in data[key])
        lines.append(f" {json.dumps(key)}: [\n{rows}\n ]" + ("," if key == "hsi1" else ""))
    lines.append("}")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    return path


def load_task_data(path: str | os.PathLike | None = None, data_dir: str | os.PathLike | None = None) -> dict:
    """The task definitions: from ``data_dir`` (live draw), else ``path``, else the shipped JSON."""
    if data_dir is not None:
        return freeze_task_data(data_dir)
    path = Path(path) if path is not None else TASK_DATA_FILE
    if not path.is_file():
        raise UserError(f"task data {path} not found: run `mic-sim tasks freeze --data DATA_DIR`")
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if data.get("version") != TASK_DATA_VERSION:
        raise UserError(
            f"task data {path}: version {data.get('version')}, expected {TASK_DATA_VERSION} "
            "(re-freeze it with `mic-sim tasks freeze`)"
        )
    for key in ("hsi1", "open_set"):
        if not data.get(key):
            raise UserError(f"task data {path}: no {key!r} rows")
    return data


# --------------------------------------------------------------------------------------------------
# samples and scenes
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneSpec:
    """Plain-data description of a task scene; ``build(joints)`` makes the ``mic_sim.sim`` scene."""

    kind: str  # "none" | "barrier" | "area" | "wall" | "object"
    params: dict = field(default_factory=dict)

    def build(self, joints=None):
        """The sim scene dataclass for one motion ``(T, 22, 3)`` (the HSI-2 bar needs the motion)."""
        if self.kind == "none":
            return None  # floor only
        from ..sim import scenes as S  # lazy: MuJoCo

        p = self.params
        if self.kind == "area":
            return S.Area(hx=p["hx"], hz=p["hz"], cx=p["cx"], cz=p["cz"])
        if self.kind == "wall":
            return S.Wall(plane=tuple(float(v) for v in p["plane"]), offset=float(p.get("offset", 0.0)),
                          exempt=tuple(p.get("exempt", ())))
        if self.kind == "object":
            return S.CarriedObject(
                p0=tuple(p["p0"]), p1=tuple(p["p1"]), mass=p["mass"], tolerance=p["tolerance"]
            )
        if self.kind == "barrier":
            x, z, yaw = bar_placement(joints, p.get("length")) if joints is not None else p["nominal"]
            return S.Barrier(
                x=float(x),
                z=float(z),
                height=p["height"],
                length=p["bar_length"],
                radius=p["radius"],
                yaw=float(yaw),
            )
        raise ValueError(f"unknown scene kind {self.kind!r}")


def bar_placement(joints, length: int | None = None, half_window: int = 5) -> tuple[float, float, float]:
    """HSI-2 bar policy: (x, z, yaw) = pelvis (x, z) at L//2 and the yaw of the line across the travel
    direction there (see module docstring)."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise ValueError(f"bar_placement: expected (T, 22, 3) joints, got {j.shape}")
    L = j.shape[0] if length is None else max(1, min(int(length), j.shape[0]))
    m = L // 2
    pel = j[:L, PELVIS][:, [0, 2]]
    # a body that does not travel at all gets the bar across its facing, i.e. along the hips
    d = travel_direction(pel, L, half_window, hips_xz=j[m, 1, [0, 2]] - j[m, 2, [0, 2]])
    # the bar runs along (-dz, dx); Barrier.yaw is measured from +x towards +z
    return float(pel[m, 0]), float(pel[m, 1]), float(np.arctan2(d[0], -d[1]))


@dataclass
class TaskSample:
    prompt: str
    length: int
    seed: int
    targets: dict
    constraints: list[Constraint]
    scene: SceneSpec
    source: str | None = None  # clip id the prompt (and HSI-1 targets) came from


def sample_seeds(n: int, seed: int) -> np.ndarray:
    """Per-sample integer seeds for ``(n, seed)``, in [1, 2^31 - 1), distinct, and prefix-stable: the
    seeds of n samples are the first n of any larger count (so 32 samples are a subset of 128)."""
    rng = np.random.default_rng(seed)
    out: list[int] = []
    seen: set[int] = set()
    while len(out) < n:
        for v in rng.integers(1, 2**31 - 1, size=n - len(out)).tolist():
            if v not in seen and len(out) < n:  # a repeat (p ~ n^2 / 2^32) is redrawn, in order
                seen.add(v)
                out.append(v)
    return np.asarray(out, dtype=np.int64)


def reference_wall(sample_seed: int, r_range: float = 3.0) -> np.ndarray:
    """GEO-1 target plane [A, B, C, D] drawn as the reference does (``f_sample_random_plane``)."""
    rng = np.random.default_rng(int(sample_seed))
    r = r_range * rng.random()
    theta = rng.random() * np.pi * 2
    x0 = r * np.cos(theta) + 1e-5
    z0 = r * np.sin(theta)
    return np.array([1.0, 0.0, z0 / x0, (-x0 * x0 - z0 * z0) / x0])


# --------------------------------------------------------------------------------------------------
# tasks
# --------------------------------------------------------------------------------------------------


class Task:
    """One benchmark task. Subclasses define the rows, targets, objective and scene."""

    name = ""
    title = ""
    scenario = "open-set"
    default_n = OPEN_SET_N
    relaxable = False
    # Bumped when a task's definition changes what its cells compute (scene, constraints): it enters
    # the benchmark cells' hash (from 2 on), so stored cells of the old definition are recomputed.
    revision = 1

    def __init__(
        self,
        data: dict | None = None,
        all_frames: bool = False,
        relaxation: bool = False,
        max_skating: float | None = None,
    ):
        """``all_frames``: whole-sequence constraints count padding frames too (reference protocol);
        ``relaxation``: ``postprocess`` applies the goal-relaxation transform (GEO-1, HOI-1)."""
        self._data = data
        self.all_frames, self.relaxation = bool(all_frames), bool(relaxation) and self.relaxable
        self.max_skating = max_skating

    @property
    def data(self) -> dict:
        if self._data is None:
            self._data = load_task_data()
        return self._data

    # -- to override -------------------------------------------------------------------------------
    def rows(self) -> list[dict]:
        """Frozen rows: dicts with caption, length (and targets / id)."""
        return self.data["open_set"]

    def targets(self, row: dict, sample_seed: int) -> dict:
        return {}

    def objective(self, targets: list[dict], lengths=None) -> ObjectiveConstraint:
        """The task objective for a batch of samples' targets (one row per sample) or one sample."""
        raise NotImplementedError

    def scene_spec(self, targets: dict, row: dict) -> SceneSpec:
        raise NotImplementedError

    def scene_objectives(self, targets: dict, length: int) -> list[ObjectiveConstraint]:
        """Objectives the task's scene adds to every method's constraints (none by default: the task
        objective already says what the scene asks). They are not part of C.Err or task success."""
        return []

    # -- shared -------------------------------------------------------------------------------------
    def max_n(self, protocol: str = "default") -> int:
        return len(self.rows())

    def n_for(self, protocol: str = "default") -> int:
        if protocol not in ("default", "full"):
            raise ValueError(f"protocol must be 'default' or 'full', got {protocol!r}")
        return self.default_n

    def samples(
        self, n: int | None = None, seed: int = 0, protocol: str = "default", simulation: bool = False
    ) -> list[TaskSample]:
        """The first ``n`` rows (default: the task's count for ``protocol``) with per-sample seeds."""
        n = self.n_for(protocol) if n is None else int(n)
        rows = self.rows()
        if not 1 <= n <= len(rows):
            raise ValueError(f"{self.name}: n must be in 1..{len(rows)}, got {n}")
        seeds = sample_seeds(n, seed)
        out = []
        for row, s in zip(rows[:n], seeds):
            tg = self.targets(row, int(s))
            length = int(row["length"])
            obj = self.objective([tg], lengths=[length])
            cons: list[Constraint] = [obj, *self.scene_objectives(tg, length), SuccessCriterion(obj),
                                      self._skating()]
            spec = self.scene_spec(tg, row)
            if simulation:
                # surrogate (task definition): the task objective plus soft foot skating, the two
                # differentiable parts of "passes the check and still meets the task"
                sur = CompositeObjective([obj, SoftFootSkating()], name=f"{self.name}-simulation-surrogate")
                cons.append(SimulationCheckCriterion(check=self._scene_check(spec), surrogate=sur,
                                                     name=f"{self.name}-simulation"))
            out.append(
                TaskSample(
                    prompt=row["caption"],
                    length=length,
                    seed=int(s),
                    targets=tg,
                    constraints=cons,
                    scene=spec,
                    source=row.get("id"),
                )
            )
        return out

    def _skating(self):
        return FootSkatingCriterion() if self.max_skating is None else FootSkatingCriterion(self.max_skating)

    def objective_for(self, samples: list[TaskSample]) -> ObjectiveConstraint:
        """One batched objective for these samples (row i = sample i), e.g. for a batched optimiser."""
        return self.objective([s.targets for s in samples], lengths=[s.length for s in samples])

    def _batch(self, joints, lengths, samples):
        j = as_joints_batch(joints)
        if len(samples) != j.shape[0]:
            raise ValueError(f"{self.name}: {j.shape[0]} motions for {len(samples)} samples")
        lens = as_lengths(lengths, j.shape[0], j.shape[1])
        return j, lens, self.objective([s.targets for s in samples], lengths=lens)

    def c_err(self, joints, lengths, samples: list[TaskSample]) -> np.ndarray:
        """``(N,)`` per-sample C.Err (m); the table value is the mean."""
        j, lens, obj = self._batch(joints, lengths, samples)
        return obj.violation(j, lens)

    def success(self, joints, lengths, samples: list[TaskSample]) -> np.ndarray:
        """``(N,)`` bool task success."""
        j, lens, obj = self._batch(joints, lengths, samples)
        return obj.success(j, lens)

    def relax(self, joints, lengths, samples: list[TaskSample]) -> np.ndarray:
        """The goal-relaxation rigid transform (GEO-1, HOI-1); other tasks return the joints unchanged."""
        return as_joints_batch(joints).astype(np.float32)

    def postprocess(self, joints, lengths, samples: list[TaskSample]) -> np.ndarray:
        """What every method's output goes through before evaluation: ``relax`` iff ``relaxation``."""
        if self.relaxation:
            return self.relax(joints, lengths, samples)
        return as_joints_batch(joints).astype(np.float32)

    def scene(self, sample: TaskSample, joints=None):
        """The sim scene of one sample (for one motion ``(T, 22, 3)`` when the scene depends on it)."""
        return sample.scene.build(None if joints is None else np.asarray(joints)[: sample.length])

    def _scene_check(self, spec: SceneSpec) -> Callable:
        """check(joints (N,T,22,3), lengths) in this sample's scene, resolved per motion (one batched
        SimulationCheck call with a scene list)."""
        holder: dict = {}

        def check(joints, lengths):
            if "sim" not in holder:
                from ..sim import SimulationCheck

                holder["sim"] = SimulationCheck()
            sim = holder["sim"]
            sim.scene = [spec.build(j[:L]) for j, L in zip(joints, lengths)]
            return sim.check(joints, lengths)

        return check

    def passes(self, joints, lengths, samples: list[TaskSample], make_check: Callable | None = None):
        """(passed ``(N,)`` bool, results): the simulation check passes in the sample's scene AND the
        task succeeds on the simulated (tracked) motion.

        Default: one ``mic_sim.sim.SimulationCheck`` call with one scene per motion. ``make_check(scene)
        -> callable(joints, lengths) -> list[SimResult]`` replaces it (called per motion).
        """
        j, lens, _ = self._batch(joints, lengths, samples)
        scenes = [self.scene(s, j[i, : int(lens[i])]) for i, s in enumerate(samples)]
        if make_check is None:
            from ..sim import SimulationCheck

            results = list(SimulationCheck(scene=scenes).check(j.astype(np.float32), lens))
        else:
            results = [make_check(sc)(j[i : i + 1, : int(lens[i])].astype(np.float32), np.array([lens[i]]))[0]
                       for i, sc in enumerate(scenes)]
        passed = np.zeros(len(samples), dtype=bool)
        for i, (s, res) in enumerate(zip(samples, results)):
            tracked = getattr(res, "tracked_joints", None)
            if not res.passed or tracked is None or len(tracked) < 1:
                continue
            tr = np.asarray(tracked, dtype=np.float64)[None]
            passed[i] = bool(self.success(tr, [min(int(lens[i]), tr.shape[1])], [s])[0])
        return passed, results

    def describe(self) -> str:
        return f"{self.name.upper()} {self.title} ({self.scenario})"


class HSI1(Task):
    """Head height at key frames 0, L//2, L-1 (known scenario: targets from real test motions)."""

    name, title, scenario, default_n = "hsi1", "head height at key frames", "known", HSI1_DEFAULT

    def rows(self):
        return self.data["hsi1"]

    def n_for(self, protocol="default"):
        super().n_for(protocol)
        return min(HSI1_FULL if protocol == "full" else HSI1_DEFAULT, len(self.rows()))

    def targets(self, row, sample_seed):
        return {"head_heights": np.asarray(row["targets"], dtype=np.float64)}

    def objective(self, targets, lengths=None):
        h = np.stack([t["head_heights"] for t in targets])
        length = int(lengths[0]) if lengths is not None and len(targets) == 1 else None
        return KeyframeHeight(h[0] if len(targets) == 1 else h, tol=TOL, length=length)

    def scene_spec(self, targets, row):
        return SceneSpec("none")  # the known scenario has no scene object: floor only


class HSI2(Task):
    """Overhead barrier: head > 1.5 m at 0 and L-1, < 0.5 m at L//2, both feet on the floor at L//2."""

    name, title = "hsi2", "overhead barrier"

    def targets(self, row, sample_seed):
        return {"head_high": 1.5, "head_low": 0.5, "foot_max": 0.0}

    def objective(self, targets, lengths=None):
        length = int(lengths[0]) if lengths is not None and len(targets) == 1 else None
        t = targets[0]
        return OverheadBarrier(t["head_high"], t["head_low"], t["foot_max"], tol=TOL, length=length)

    def __init__(self, *args, bar_clearance: float = 0.0, bar_margin: float = 0.10, bar_lead: float = 0.0,
                 **kwargs):
        """``bar_clearance`` > 0 adds :class:`BarClearance` (body balls of ``bar_margin``, the slab
        widened by ``bar_lead`` on each side) with that weight to every method's constraints (our
        addition; off by default, see ``scene_objectives``)."""
        super().__init__(*args, **kwargs)
        self.bar_clearance, self.bar_margin = float(bar_clearance), float(bar_margin)
        self.bar_lead = float(bar_lead)

    def scene_objectives(self, targets, length):
        # The bar stands where the motion's own mid-frame pelvis is, so the reference's head and feet
        # terms do not ask the body to travel under it: every HSI-2 motion of every row collides.
        # Off by default: at weight 10 MIC's references cleared the bar on most samples, but the
        # tracked bodies still touched it (or, with a 0.3 m lead, sank into the floor) and C.Err rose
        # past the task tolerance (docs/ARCHITECTURE.md).
        if self.bar_clearance <= 0:
            return []
        bar = BarClearance(BAR_HEIGHT, BAR_RADIUS, body_radius=self.bar_margin,
                           head_radius=self.bar_margin + 0.05, lead=self.bar_lead)
        return [CompositeObjective([bar], [self.bar_clearance], name=bar.name)]

    def scene_spec(self, targets, row):
        pel = np.asarray(row.get("pelvis_xz", [[0, 0], [0, 1], [0, 2]]), dtype=np.float64)
        d = pel[2] - pel[0]
        yaw = float(np.arctan2(d[0], -d[1])) if np.linalg.norm(d) > 1e-3 else 0.0
        return SceneSpec(
            "barrier",
            {
                "height": BAR_HEIGHT,
                "bar_length": BAR_LENGTH,
                "radius": BAR_RADIUS,
                "length": int(row["length"]),
                "nominal": [float(pel[1, 0]), float(pel[1, 1]), yaw],
            },
        )


class HSI3(Task):
    """Limited area: every joint inside |x| < 1, |z| < 1 on every frame."""

    name, title = "hsi3", "limited area"
    HALF = 1.0

    def targets(self, row, sample_seed):
        return {"center": (0.0, 0.0), "half_size": (self.HALF, self.HALF)}

    def objective(self, targets, lengths=None):
        t = targets[0]
        return AreaConstraint(t["center"], t["half_size"], tol=TOL, all_frames=self.all_frames)

    def scene_spec(self, targets, row):
        (cx, cz), (hx, hz) = targets["center"], targets["half_size"]
        return SceneSpec("area", {"hx": hx, "hz": hz, "cx": cx, "cz": cz})


class GEO1(Task):
    """Left wrist on a vertical wall on every frame; one wall per sample (r ~ U[0,3), angle ~ U[0,2pi))."""

    name, title, relaxable = "geo1", "left wrist on a wall", True
    revision = 2  # 2: the wall stands WALL_OFFSET behind the plane and lets the left hand touch it

    def targets(self, row, sample_seed):
        return {"plane": reference_wall(sample_seed)}

    def objective(self, targets, lengths=None):
        p = np.stack([t["plane"] for t in targets])
        return PlaneConstraint(p[0] if len(targets) == 1 else p, tol=TOL, all_frames=self.all_frames)

    def scene_spec(self, targets, row):
        # The plane is where the wrist JOINT goes; a touching hand's surface lies beyond it (the hand
        # sphere sits 6 cm past the wrist, the forearm's end cap 4 cm around it), so the solid wall
        # stands the task's tolerance behind the plane and does not stop the left hand itself, whose
        # depth the task's C.Err judges on the tracked body. Every other part collides as before.
        return SceneSpec("wall", {"plane": [float(v) for v in targets["plane"]], "offset": WALL_OFFSET,
                                  "exempt": ["g_hand_l"]})

    def relax(self, joints, lengths, samples):
        j = as_joints_batch(joints)
        return relax_plane_goal(
            j, lengths, np.stack([s.targets["plane"] for s in samples]), all_frames=self.all_frames
        )


class HOI1(Task):
    """Move an object with the left wrist from p0 (frame 0) to p1 (frame L-1)."""

    name, title, relaxable = "hoi1", "move an object A -> B", True

    def rows(self):
        rows = []
        for i in range(32):
            prompt, p0, p1, lens = HOI1_ROWS[i % 8]
            rows.append({"caption": prompt, "length": lens[i // 8], "p0": p0, "p1": p1})
        return rows

    def targets(self, row, sample_seed):
        return {"p0": np.asarray(row["p0"], dtype=np.float64), "p1": np.asarray(row["p1"], dtype=np.float64)}

    def objective(self, targets, lengths=None):
        t = np.stack([np.concatenate([x["p0"], x["p1"]]) for x in targets])
        length = int(lengths[0]) if lengths is not None and len(targets) == 1 else None
        return KeyframePositions(t[0] if len(targets) == 1 else t, tol=TOL, length=length)

    def scene_spec(self, targets, row):
        return SceneSpec(
            "object",
            {
                "p0": [float(v) for v in targets["p0"]],
                "p1": [float(v) for v in targets["p1"]],
                "mass": OBJECT_MASS,
                "tolerance": OBJECT_TOLERANCE,
            },
        )

    def relax(self, joints, lengths, samples):
        t = np.stack([np.concatenate([s.targets["p0"], s.targets["p1"]]) for s in samples])
        return relax_segment_goal(joints, lengths, t)


TASKS: dict[str, type[Task]] = {"hsi1": HSI1, "hsi2": HSI2, "hsi3": HSI3, "geo1": GEO1, "hoi1": HOI1}


def task_names() -> list[str]:
    return list(TASKS)


def get_task(name: str, data: dict | None = None, **options) -> Task:
    """Task by name ("hsi3", "HSI-3", ...); ``data`` = task data dict (default: the shipped JSON)."""
    key = re.sub(r"[^a-z0-9]", "", str(name).lower())
    if key not in TASKS:
        raise ValueError(f"unknown task {name!r}; known: {', '.join(TASKS)}")
    return TASKS[key](data=data, **options)
