"""HumanML3D-like template captions from source labels (Bandai content+style, CMU text, HDM05 classes,
the lowmotion clips' phases).

Several paraphrases per clip, chosen deterministically from ``numpy.random.Generator`` seeded by the
caller. ``swap_left_right`` makes the captions of mirrored copies (HumanML3D ``swap_left_right``).
"""

from __future__ import annotations

import re

import numpy as np

SUBJECTS = ("a person", "someone", "a human", "the person", "a figure")

# Bandai content label -> verb phrases (3rd person singular, no subject)
BANDAI_CONTENT: dict[str, tuple[str, ...]] = {
    "walk": ("walks forward", "walks straight ahead", "takes a walk forward", "walks in a straight line"),
    "run": ("runs forward", "jogs forward", "runs straight ahead", "is running forward"),
    "dash": ("sprints forward", "dashes forward quickly", "runs forward very fast"),
    "walk-back": ("walks backward", "walks backwards", "steps backward several times"),
    "walk-left": ("walks to the left", "walks sideways to the left", "steps to the left"),
    "walk-right": ("walks to the right", "walks sideways to the right", "steps to the right"),
    "walk-turn-left": ("walks forward and turns left", "walks and turns to the left",
                       "walks in a curve to the left"),
    "walk-turn-right": ("walks forward and turns right", "walks and turns to the right",
                        "walks in a curve to the right"),
    "bow": ("bows", "bows forward politely", "bends forward in a bow"),
    "bye": ("waves goodbye", "waves a hand to say goodbye", "says goodbye with a wave"),
    "byebye": ("waves goodbye with both hands", "waves both hands to say goodbye",
               "waves goodbye energetically"),
    "guide": ("points the way with one arm", "gestures to guide someone", "shows the way with a hand"),
    "respond": ("responds with a gesture", "answers with a hand gesture"),
    "call": ("calls someone over with a hand", "beckons someone to come"),
    "punch": ("throws punches", "punches forward", "boxes with the fists"),
    "kick": ("kicks forward", "kicks with a leg", "performs a kick"),
    "slash": ("slashes with an arm", "swings an arm like a sword", "makes a slashing motion"),
    "dance-short": ("dances", "does a short dance", "dances in place"),
    "dance-long": ("dances", "performs a dance", "dances for a while"),
    "wave-both-hands": ("waves both hands", "waves with both hands", "waves both arms above the head"),
    "wave-left-hand": ("waves the left hand", "waves with the left hand", "waves the left arm"),
    "wave-right-hand": ("waves the right hand", "waves with the right hand", "waves the right arm"),
    "raise-up-both-hands": ("raises both hands", "raises both arms up", "lifts both hands over the head"),
    "raise-up-left-hand": ("raises the left hand", "raises the left arm up", "lifts the left hand up"),
    "raise-up-right-hand": ("raises the right hand", "raises the right arm up", "lifts the right hand up"),
}

# Bandai style label -> (adverbial phrases, adjective for "a/an <adj> person")
BANDAI_STYLE: dict[str, tuple[tuple[str, ...], str | None]] = {
    "normal": ((), None),
    "happy": (("happily", "in a happy manner", "cheerfully"), "happy"),
    "sad": (("sadly", "in a sad manner", "with a sad posture"), "sad"),
    "angry": (("angrily", "in an angry manner", "furiously"), "angry"),
    "proud": (("proudly", "in a proud manner", "with a proud posture"), "proud"),
    "not-confident": (("timidly", "without confidence", "in an unsure manner"), "timid"),
    "masculinity": (("in a masculine manner", "in a manly way"), "masculine"),
    "masculine": (("in a masculine manner", "in a manly way"), "masculine"),
    "feminine": (("in a feminine manner", "in a graceful feminine way"), "feminine"),
    "childish": (("like a child", "in a childish manner", "playfully like a kid"), "childish"),
    "youthful": (("in a youthful manner", "energetically like a young person"), "young"),
    "old": (("like an old person", "in an elderly manner", "slowly like an old man"), "old"),
    "elderly": (("in an elderly manner", "like an old person", "slowly like an elderly person"), "elderly"),
    "tired": (("tiredly", "in a tired manner", "wearily"), "tired"),
    "exhausted": (("in an exhausted manner", "wearily", "as if exhausted"), "exhausted"),
    "active": (("actively", "energetically", "in an active manner"), "energetic"),
    "musical": (("rhythmically", "like in a musical", "in a theatrical manner"), "theatrical"),
    "giant": (("like a giant", "with heavy giant steps", "in a heavy lumbering manner"), "giant"),
    "chimpira": (("like a thug", "in a swaggering manner", "with a thuggish swagger"), "swaggering"),
}

HDM05_CLASSES: dict[str, tuple[str, ...]] = {
    "depositFloorR": ("bends down and puts something on the floor with the right hand",
                      "reaches down to the floor with the right hand", "places an object on the ground"),
    "elbowToKnee1RepsLelbowStart": ("touches the left elbow to the right knee and then the other way round",
                                    "does an elbow to knee exercise", "brings an elbow to the opposite knee"),
    "grabHighR": ("reaches up high with the right hand to grab something",
                  "grabs something from a high shelf with the right hand",
                  "stretches the right arm up to grab"),
    "hopBothLegs1hops": ("hops on both legs", "jumps once with both feet", "does a small hop with both feet"),
    "jogLeftCircle4StepsRstart": ("jogs in a circle to the left", "jogs and turns left",
                                  "runs slowly in a left curve"),
    "kickLFront1Reps": ("kicks forward with the left leg", "does a front kick with the left foot",
                        "kicks with the left leg"),
    "lieDownFloor": ("lies down on the floor", "gets down and lies on the ground", "lies down on the ground"),
    "rotateArmsBothBackward1Reps": ("rotates both arms backward", "circles both arms backwards",
                                    "swings both arms in backward circles"),
    "sneak2StepsLStart": ("sneaks forward", "tiptoes forward quietly", "sneaks forward carefully"),
    "squat1Reps": ("squats down and stands up", "does a squat", "bends the knees into a squat and rises"),
    "throwBasketball": ("throws a basketball", "throws a ball with both hands", "makes a basketball throw"),
}

# CMU description keyword -> verb phrases (first match wins; checked on the lower-cased description)
CMU_KEYWORDS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("slow walk/stride", ("walks slowly with long strides", "walks forward slowly, taking long steps")),
    ("exaggerated stride", ("walks with exaggerated strides", "walks forward taking very long steps")),
    ("walk/stride", ("walks with long strides", "strides forward")),
    ("slow walk", ("walks slowly", "walks forward slowly", "takes a slow walk")),
    ("brisk walk", ("walks briskly", "walks forward quickly", "walks at a brisk pace")),
    ("uneven terrain", ("walks carefully over uneven ground", "walks on uneven terrain",
                        "steps over uneven ground")),
    ("run/jog", ("runs and jogs forward", "jogs forward", "runs forward")),
    ("basketball - backward dribble", ("dribbles a basketball while moving backward",
                                       "moves backward dribbling a ball")),
    ("basketball - sideways dribble", ("dribbles a basketball while moving sideways",
                                       "moves sideways dribbling a ball")),
    ("left turns", ("dribbles a basketball forward and turns left",)),
    ("right turns", ("dribbles a basketball forward and turns right",)),
    ("shoot", ("dribbles a basketball and shoots", "dribbles a ball and takes a shot")),
    ("dribble", ("dribbles a basketball forward", "dribbles a ball while moving forward")),
    ("jump up to grab", ("jumps up to grab something and reaches on tiptoe",
                         "jumps up and reaches for something overhead")),
    ("forward jump", ("jumps forward", "does a forward jump", "leaps forward")),
    ("jump, balance", ("jumps and balances", "jumps and keeps balance")),
    ("forward jumps", ("jumps forward and turns around", "does forward jumps and turns around")),
    ("jump down", ("climbs and jumps down", "climbs up and jumps down")),
    ("climb, sit", ("climbs, sits and lowers to the ground", "climbs up and sits down")),
    ("jump", ("jumps", "jumps in place", "jumps up")),
    ("punch", ("punches and strikes", "throws punches", "strikes with the fists")),
    ("bend over", ("bends over, scoops something up and rises", "bends down to pick something up")),
    ("swordplay", ("fights with a sword", "swings a sword", "practices swordplay")),
    ("wash self", ("washes themselves", "mimes washing the body")),
    ("dance", ("dances", "performs a ballet dance", "dances gracefully")),
    ("walk", ("walks forward", "walks", "walks straight ahead")),
    ("run", ("runs forward", "runs", "runs straight ahead")),
)


# lowmotion (SOURCES.md §6): per clip (file stem), its phases (name, start s, stop s or None = the end,
# verb phrases). Times are seconds of the source file, read off forward kinematics of each clip (head,
# pelvis, knee and wrist heights, heading and travel at 20 fps); phases may overlap, each is its own window
# (HumanML3D likewise captions sub-segments). In the clip notes "head" is the canonical head height.
LOWMOTION_PHASES: dict[str, tuple[tuple[str, float, float | None, tuple[str, ...]], ...]] = {
    # SFU: walks 1.5 m (0-1.9 s), turns around while getting down (2-4.5 s; knees down at 4 s), crawls back
    # on hands and knees (4.5-11 s; knees and wrists on the floor, head 0.3-0.5 m), raises the right arm
    # (11-12.3 s) and lies down flat (head 0.23 m at 13 s).
    "0007_Crawling001": (
        ("walk_down_crawl", 0.0, 9.8, (
            "walks forward, turns around, gets down on the floor and crawls",
            "walks a few steps, turns back and crawls away on hands and knees",
            "gets down on the floor and crawls")),
        ("get_down", 1.6, 5.5, (
            "stops, turns around and gets down on hands and knees",
            "turns around and gets down on the floor on all fours",
            "kneels down onto hands and knees")),
        ("crawl", 4.5, 11.0, (
            "crawls forward on hands and knees", "crawls on all fours", "crawls forward on the floor")),
        ("lie_down", 10.9, None, (
            "kneels on all fours, raises the right arm and lies down flat on the floor",
            "on hands and knees lifts the right hand and then lies down on the stomach")),
    ),
    # SFU: stands, kneels on the left knee (0.5-2 s), dives into a forward roll (2-2.8 s; head 0.04 m),
    # gets up (standing 4.3 s), turns around (4.3-5 s), kneels (5.5-7.2 s), rolls forward again (7.3-8 s)
    # and gets up (9.3 s); head 1.46-1.49 m when standing.
    "0017_ParkourRoll001": (
        ("roll_twice", 0.0, 9.8, (
            "rolls forward on the floor, stands up, turns around and rolls forward again",
            "does a forward roll, gets up, turns back and does another forward roll",
            "rolls forward on the ground and stands up, twice")),
        ("roll", 0.0, 4.6, (
            "kneels down, rolls forward on the floor and stands up",
            "does a forward roll over the shoulder and gets back up",
            "rolls forward on the floor and stands up")),
        ("turn_roll", 4.3, None, (
            "turns around, kneels down, rolls forward and stands up",
            "turns back and does a forward roll on the ground, then stands up",
            "rolls forward on the floor and stands up")),
    ),
    # DeepMimic: one crawl cycle, knees and forearms on the floor (pelvis 0.17-0.40 m, head 0.3-0.4 m),
    # 0.75 m forward.
    "humanoid3d_crawl": (
        ("crawl", 0.0, None, (
            "crawls forward on the floor", "crawls forward on all fours, low to the ground",
            "crawls forward on knees and forearms")),
    ),
    # DeepMimic: lying face down (head 0.25 m), pushes up onto hands and feet and stands (head 1.54 m).
    "humanoid3d_getup_facedown": (
        ("get_up", 0.0, None, (
            "gets up from lying face down", "pushes up off the floor and stands up",
            "lies face down on the floor and gets up")),
    ),
    # DeepMimic: lying on the back, rocks back with the legs up (0.7-1.5 s), rolls forward to sitting
    # (2 s), crouches and stands (head 1.51 m at 3.8 s).
    "humanoid3d_getup_faceup": (
        ("get_up", 0.0, None, (
            "gets up from lying on the back", "lies on the back, sits up and stands up",
            "rocks back and forth on the back and gets up to standing")),
    ),
    # DeepMimic: standing (head 1.56 m), a forward roll (head 0.15 m at 0.85 s), standing again (1.55 m).
    "humanoid3d_roll": (
        ("roll", 0.0, None, (
            "rolls forward on the floor and stands up", "does a forward roll and gets back up",
            "dives into a forward roll and stands up")),
    ),
    # CMU 139_09 "Ducking": stands (head 1.49 m), ducks low (2.0-3.2 s, head 0.73 m), stands (4.3-5 s, head
    # 1.56 m), ducks again (5.3-6.8 s, head 0.79 m) and stands (head 1.60 m); in place (0.2 m travel).
    "139_09": (
        ("duck_twice", 0.0, None, (
            "ducks down low twice, standing back up in between", "crouches down quickly and stands up, twice",
            "ducks down low and stands back up two times")),
        ("duck", 0.0, 4.9, (
            "ducks down low and stands back up", "quickly crouches down and stands up again",
            "ducks down as if avoiding something and rises")),
        ("duck_again", 4.5, None, (
            "ducks down low and stands back up", "quickly crouches down and stands up again",
            "ducks down as if avoiding something and rises")),
    ),
    # CMU 127_29 "Run Duck Underneath": runs at ~3 m/s, ducks under something (head 0.60 m at 0.7 s) and runs
    # on; 34 frames at 20 fps after the Daz blend-in frames are trimmed: too short for 40 rows.
    "127_29": (
        ("run_duck", 0.0, None, (
            "runs forward and ducks under something", "runs, ducks down low and keeps running",
            "ducks under an obstacle while running")),
    ),
    # CMU 77_14 "careful creeping" (60 fps): bent over (torso ~50 deg forward, head 1.25-1.35 m), creeps
    # about 4 m toward the body's right (0-8.8 s), then back toward its left, facing the same way.
    "77_14": (
        ("sneak_right", 0.0, 8.9, (
            "sneaks to the right, bent over", "creeps carefully sideways to the right in a crouch",
            "sneaks sideways to the right")),
        ("sneak_left", 8.7, None, (
            "sneaks to the left, bent over", "creeps carefully sideways to the left in a crouch",
            "sneaks sideways to the left")),
    ),
}


def lowmotion_phases(stem: str) -> list[tuple[float, float | None, str]] | None:
    """``[(start_s, stop_s, name), ...]`` of a lowmotion clip (for ``process_take``); None if unknown."""
    phases = LOWMOTION_PHASES.get(stem)
    return None if phases is None else [(a, b, name) for name, a, b, _ in phases]


def lowmotion_captions(stem: str, phase: str, rng: np.random.Generator, n: int = 4) -> list[str]:
    for name, _, _, verbs in LOWMOTION_PHASES[stem]:
        if name == phase:
            return _compose(verbs, rng, n)
    raise KeyError(f"lowmotion clip {stem!r} has no phase {phase!r}")


def _finish(subject: str, verb: str, tail: str = "") -> str:
    text = f"{subject} {verb}{(' ' + tail) if tail else ''}".strip()
    return text[0].lower() + text[1:] + "."


def _pick(rng: np.random.Generator, seq, k: int):
    k = min(k, len(seq))
    return [seq[i] for i in rng.choice(len(seq), size=k, replace=False)]


def compose_captions(verbs: tuple[str, ...], rng: np.random.Generator, n: int = 4) -> list[str]:
    """``n`` captions drawn (by ``rng``) from every subject phrase with every verb phrase of ``verbs``."""
    return _compose(verbs, rng, n)


def _compose(verbs: tuple[str, ...], rng: np.random.Generator, n: int, adverbs: tuple[str, ...] = (),
             adjective: str | None = None) -> list[str]:
    cands = []
    for v in verbs:
        for s in SUBJECTS:
            if adverbs:
                for a in adverbs:
                    cands.append(_finish(s, v, a))
            else:
                cands.append(_finish(s, v))
        if adjective:
            art = "an" if adjective[0] in "aeiou" else "a"
            cands.append(_finish(f"{art} {adjective} person", v))
    cands = sorted(set(cands))
    return _pick(rng, cands, n)


def bandai_captions(content: str, style: str, rng: np.random.Generator, n: int = 4) -> list[str]:
    if content not in BANDAI_CONTENT:
        raise KeyError(f"unknown Bandai content {content!r}")
    adverbs, adj = BANDAI_STYLE.get(style, ((style.replace("-", " ") + " style",), None))
    if not adverbs:
        adverbs = ()
    return _compose(BANDAI_CONTENT[content], rng, n, adverbs, adj)


def hdm05_captions(label: str, rng: np.random.Generator, n: int = 4) -> list[str]:
    verbs = HDM05_CLASSES.get(label)
    if verbs is None:
        words = re.sub(r"([a-z])([A-Z0-9])", r"\1 \2", label).lower()
        verbs = (f"performs the action {words}",)
    return _compose(verbs, rng, n)


def cmu_captions(description: str, rng: np.random.Generator, n: int = 4) -> list[str]:
    d = description.lower().strip()
    for key, verbs in CMU_KEYWORDS:
        if key in d:
            caps = _compose(verbs, rng, max(n - 1, 1) if len(d.split()) > 2 else n)
            break
    else:
        caps = []
    if not caps or len(d.split()) > 2:  # keep the source wording when it says more than the template
        caps.append(_finish("a person", "performs this motion: " + d.replace("/", " or ")))
    return caps[:n]


_SWAPS = {"left": "right", "right": "left", "clockwise": "counterclockwise",
          "counterclockwise": "clockwise", "counter-clockwise": "clockwise"}
_SWAP_RE = re.compile(r"\b(counter-clockwise|counterclockwise|clockwise|left|right)\b", re.IGNORECASE)


def swap_left_right(text: str) -> str:
    """Swap left <-> right and clockwise <-> counterclockwise (word-wise, case kept for the first letter)."""

    def repl(m: re.Match) -> str:
        w = m.group(0)
        out = _SWAPS[w.lower()]
        return out.capitalize() if w[0].isupper() else out

    return _SWAP_RE.sub(repl, text)
