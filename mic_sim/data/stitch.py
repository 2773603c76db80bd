"""Stitched clips: stand -> floor -> stand, joined from pieces of the lowmotion takes (issue #17, HSI-2).

HSI-2 asks for the head above 1.5 m at the first and last frame and below 0.5 m in the middle, while the
body travels under a bar. The recorded data has one such clip (DeepMimic's roll), so a prior cannot learn
it. The lowmotion takes hold the pieces: SFU ``0007_Crawling001`` walks, turns, gets down on hands and
knees, crawls and lies down flat; DeepMimic's ``humanoid3d_getup_facedown`` gets up from lying face down.
A :class:`Stitch` joins pieces of the canonical phase windows:

1. each next piece is turned about the vertical and moved in x/z so that its first frame's root and facing
   sit on the previous piece's frame ``-blend`` (the start of their overlap);
   The cut itself moves by up to ``search`` frames to where the two poses are closest;
2. over the ``blend`` overlapping frames the poses cross-fade with a smoothstep weight: each bone's
   direction interpolated, the root lerped, bones kept at their canonical lengths; frames the cross-fade
   pushes below the floor are raised locally;
3. the clip is canonicalised and encoded like every other window.

This is synthetic data and says so: the clips have source ``lowmotion`` (train only, drawn with that
source's weight), take ``lowmotion/stitched/<name>``, ids ``lowmotion-stitched/<name>/stitch/0000``, and
the manifest lists their pieces. A stitch whose pieces are not in the build (``--limit``, an archive left
out) is skipped with the reason (``manifest["stitches_skipped"]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mic_sim.motion import quaternion as Q
from mic_sim.motion.features import canonicalize, face_z_rotation
from mic_sim.motion.skeleton import CANONICAL_OFFSETS, FPS, KINEMATIC_CHAIN, MAX_FRAMES

from .captions import compose_captions

STITCH_PHASE = "stitch"
STITCH_VARIANT = "lowmotion-stitched"


@dataclass(frozen=True)
class Piece:
    """Frames ``[start_s, stop_s)`` (seconds from the first frame of the first, unmirrored window of the
    phase ``phase`` of the lowmotion clip ``stem``; ``stop_s`` None = the window's end)."""

    stem: str
    phase: str
    start_s: float = 0.0
    stop_s: float | None = None

    def frames(self, n: int) -> slice:
        a = int(round(self.start_s * FPS))
        b = n if self.stop_s is None else min(n, int(round(self.stop_s * FPS)))
        return slice(a, b)

    def label(self) -> str:
        stop = "end" if self.stop_s is None else f"{self.stop_s:g} s"
        return f"{self.stem}/{self.phase} [{self.start_s:g} s, {stop})"


@dataclass(frozen=True)
class Stitch:
    name: str
    pieces: tuple[Piece, ...]
    verbs: tuple[str, ...]  # verb phrases of the captions ("gets down on the floor and ...")
    blend: int = 8  # frames of overlap cross-faded between consecutive pieces
    search: int = 20  # each cut may move by up to this many frames to where the poses are closest


_SFU, _GETUP = "0007_Crawling001", "humanoid3d_getup_facedown"
# SFU walk_down_crawl (0-9.8 s of the file): walks 0-1.9 s, turns while getting down 2-4.5 s, crawls
# from 4.5 s; lie_down (10.9 s - end): on all fours, lies flat; DeepMimic get_up: face down -> standing
# (LOWMOTION_PHASES in captions.py).
# Each stitch starts walking (head above 1.5 m) and stays within one 196-row window.
STITCHES: tuple[Stitch, ...] = (
    Stitch("walk_crawl_getup",
           (Piece(_SFU, "walk_down_crawl", 1.0, 6.2), Piece(_SFU, "lie_down"), Piece(_GETUP, "get_up")),
           ("walks, turns around, gets down and crawls, then lies down and gets back up",
            "walks a few steps, drops down to crawl on all fours and stands back up",
            "goes from walking to crawling on the floor and back up to standing")),
    Stitch("walk_down_lie_getup",
           (Piece(_SFU, "walk_down_crawl", 0.5, 5.0), Piece(_SFU, "lie_down"), Piece(_GETUP, "get_up")),
           ("walks, turns and gets down on the floor, lies flat and stands back up",
            "walks forward, kneels down onto all fours, lies on the stomach and gets up again",
            "goes down to the floor and gets back up")),
    Stitch("walk_down_crawl_lie_getup",
           (Piece(_SFU, "walk_down_crawl", 0.3, 5.6), Piece(_SFU, "lie_down"), Piece(_GETUP, "get_up")),
           ("walks, gets down on hands and knees, crawls, lies flat on the floor and gets back up",
            "walks, goes down onto all fours and crawls, lies down on the stomach and stands up again",
            "crawls along the floor, lies down and then gets up")),
)


def smoothstep_weights(n: int) -> np.ndarray:
    """Cross-fade weights of the next piece over ``n`` overlapping frames, strictly inside (0, 1)."""
    u = (np.arange(n) + 0.5) / n
    return u * u * (3.0 - 2.0 * u)


def align(prev_frame: np.ndarray, piece: np.ndarray) -> np.ndarray:
    """``piece (T, 22, 3)`` turned about +Y and moved in x/z so that its frame 0 has the root x/z and the
    facing of ``prev_frame (22, 3)`` (heights are kept: every piece is already on the floor)."""
    q = Q.qmul(Q.qinv(face_z_rotation(prev_frame)), face_z_rotation(piece[0]))  # piece facing -> prev facing
    turned = Q.qrot(np.broadcast_to(q, piece.shape[:-1] + (4,)), piece)
    shift = (prev_frame[0] - turned[0, 0]) * np.array([1.0, 0.0, 1.0])
    return turned + shift


def pose_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean joint distance (m) of two frames ``(22, 3)`` once ``b`` is aligned onto ``a`` (:func:`align`)."""
    return float(np.linalg.norm(align(a, b[None])[0] - a, axis=-1).mean())


def best_cut(prev: np.ndarray, nxt: np.ndarray, search: int, blend: int) -> tuple[int, int]:
    """Frames ``(i, k)``: the overlap starts at ``prev[i]`` and at ``nxt[k]``, chosen among the last
    ``search`` overlap starts of ``prev`` and the first ``search`` frames of ``nxt`` to make the two poses
    closest (:func:`pose_distance`), the usual motion-graph transition choice."""
    starts = range(max(0, len(prev) - blend - search + 1), len(prev) - blend + 1)
    heads = range(0, max(1, min(search, len(nxt) - blend)))
    cost = [(pose_distance(prev[i], nxt[k]), -i, k) for i in starts for k in heads]
    _, i, k = min(cost)
    return -i, k


def blend_poses(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross-fade of two clips of equal length ``(n, 22, 3)`` on the canonical skeleton: each bone's
    direction is interpolated (normalised lerp) and the root lerped with :func:`smoothstep_weights`, and
    the bones keep their canonical lengths (a plain cross-fade of positions shortens limbs between unlike
    poses)."""
    w = smoothstep_weights(len(a))[:, None]
    out = np.empty_like(a)
    out[:, 0] = (1.0 - w) * a[:, 0] + w * b[:, 0]
    lengths = np.linalg.norm(CANONICAL_OFFSETS, axis=-1)
    for chain in KINEMATIC_CHAIN:
        for p, c in zip(chain[:-1], chain[1:]):
            da, db = a[:, c] - a[:, p], b[:, c] - b[:, p]
            d = (1.0 - w) * da / np.linalg.norm(da, axis=-1, keepdims=True) + \
                w * db / np.linalg.norm(db, axis=-1, keepdims=True)
            n = np.linalg.norm(d, axis=-1, keepdims=True)
            d = np.where(n > 1e-6, d / np.maximum(n, 1e-6), np.where(w < 0.5, da, db))  # opposite: switch
            out[:, c] = out[:, p] + lengths[c] * d / np.linalg.norm(d, axis=-1, keepdims=True)
    return out


def lift_out_of_floor(joints: np.ndarray, ramp: int = 4) -> np.ndarray:
    """Raise frames whose lowest joint is below the floor (y = 0) by that depth, with the lift spread
    over ``ramp`` frames on each side, so a cross-fade that dips does not lift the whole clip when it is
    canonicalised."""
    dip = np.maximum(0.0, -joints[..., 1].min(-1))
    if not np.any(dip > 0):
        return joints
    lift = dip.copy()
    for s in range(1, ramp + 1):  # a max-filter that decays linearly with distance
        f = 1.0 - s / (ramp + 1)
        lift[s:] = np.maximum(lift[s:], f * dip[:-s])
        lift[:-s] = np.maximum(lift[:-s], f * dip[s:])
    out = joints.copy()
    out[..., 1] += lift[:, None]
    return out


def join(pieces: list[np.ndarray], blend: int, search: int = 0) -> np.ndarray:
    """Joints of consecutive ``pieces`` (canonical skeleton) joined with ``blend`` cross-faded frames each
    (module docstring, steps 1-2); with ``search`` > 0 each cut moves by up to that many frames to where
    the poses are closest (:func:`best_cut`)."""
    if not pieces:
        raise ValueError("join: no pieces")
    out = np.asarray(pieces[0], dtype=np.float64)
    for nxt in pieces[1:]:
        nxt = np.asarray(nxt, dtype=np.float64)
        if min(len(out), len(nxt)) <= blend:
            raise ValueError(f"join: a piece of {min(len(out), len(nxt))} frames cannot overlap {blend}")
        if not blend:
            out = np.concatenate([out, align(out[-1], nxt)[1:]])
            continue
        i, k = best_cut(out, nxt, search, blend) if search else (len(out) - blend, 0)
        nxt = align(out[i], nxt[k:])
        out = np.concatenate([out[:i], blend_poses(out[i:i + blend], nxt[:blend]), nxt[blend:]])
    return lift_out_of_floor(out)


def stitch_joints(pieces: list[np.ndarray], blend: int, search: int = 0) -> np.ndarray:
    """The stitched clip ``(T, 22, 3)``: joined and canonicalised (pieces must be on the canonical
    skeleton, as every window of the build is)."""
    return canonicalize(join(pieces, blend, search)).astype(np.float32)


def _phase_window(results: list[dict], stem: str, phase: str):
    """Joints of the first unmirrored window of ``phase`` of the lowmotion clip ``stem``, or None."""
    best = None
    for r in results:
        if not r.get("ok", True) or r.get("stem") != stem or r.get("stitched"):
            continue
        for start, mirrored, joints, _feats, ph in r["windows"]:
            if ph == phase and not mirrored and (best is None or start < best[0]):
                best = (start, joints)
    return None if best is None else best[1]


def build_stitches(results: list[dict], encode_windows, stitches=STITCHES, max_frames: int = MAX_FRAMES + 1
                   ) -> tuple[list[dict], list[dict]]:
    """Stitched results (in the form of the build's worker results) and skipped entries with reasons.

    ``encode_windows(joints, start, phase) -> [(start, mirrored, joints, features, phase), ...]`` encodes one
    canonical clip (and its mirror), as the build does for every window.
    """
    out, skipped = [], []
    for s in stitches:
        name = f"stitched:{s.name}"
        parts, missing = [], []
        for p in s.pieces:
            w = _phase_window(results, p.stem, p.phase)
            if w is None:
                missing.append(p.label())
                continue
            parts.append(np.asarray(w, dtype=np.float64)[p.frames(len(w))])
        if missing:
            skipped.append({"file": name, "source": "lowmotion",
                            "reason": f"stitch: pieces not in this build: {', '.join(missing)}"})
            continue
        try:
            joints = stitch_joints(parts, s.blend, s.search)
            if len(joints) > max_frames:
                raise ValueError(f"{len(joints)} frames, more than one window ({max_frames})")
            windows = encode_windows(joints, 0, STITCH_PHASE)
        except ValueError as err:
            skipped.append({"file": name, "source": "lowmotion", "reason": f"stitch: {err}"})
            continue
        out.append({"name": name, "source": "lowmotion", "variant": STITCH_VARIANT, "stem": s.name,
                    "take": f"lowmotion/stitched/{s.name}", "labels": {}, "ok": True, "rig": "stitched",
                    "src_fps": float(FPS), "src_frames": int(len(joints)), "frames_20fps": int(len(joints)),
                    "windows": windows, "stitched": True, "pieces": [p.label() for p in s.pieces],
                    "blend": s.blend, "search": s.search})
    return out, skipped


def stitch_captions(name: str, rng: np.random.Generator, n: int = 4) -> list[str]:
    for s in STITCHES:
        if s.name == name:
            return compose_captions(s.verbs, rng, n)
    raise KeyError(f"no stitch named {name!r}")
