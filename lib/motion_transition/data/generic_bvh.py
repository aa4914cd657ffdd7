"""Generic BVH data sets (``--dataset bvh``): any folder or zip of BVH files of one skeleton.

The named data sets (:mod:`.datasets`) know their skeletons and file names; for any other set
of BVH files this module supplies what :func:`~.datasets.build_motion_data` needs to know. All
files must share one hierarchy (the builder names the first file that does not); each joint
may have any channels and Euler order the BVH reader supports.

Hip and legs (:func:`find_leg_joints`)
    The hip and the 8 leg joints (``Skeleton.lower`` order: left upper leg, lower leg, foot,
    toe, then the same on the right) are found by name. A name is read case-insensitively,
    any namespace dropped (``mixamorig:LeftUpLeg`` -> ``LeftUpLeg``), as words (``_ . - :``,
    spaces and camel case separate them; numbers are left out), one of which gives the side:
    ``Left``/``Right``/``L``/``R``, before or after the rest (``LeftUpLeg``, ``UpperLeg_L``,
    ``thigh_l``, ``L_Thigh``, ``LThigh``, ``Bip01 L Thigh``). The words after the side name
    the part, read from their end (so ``Character1_LeftUpLeg`` is an upper leg, while
    ``LeftToe_End``, ``LeftFootIK`` and ``thigh_twist_01_l`` are nothing):

    * upper leg: ``UpLeg``, ``UpperLeg``, ``Thigh``, ``Femur``; only where a side has none of
      these, ``Hip`` (the ``LeftHip``/``LeftKnee`` scheme; CMU's ``LHipJoint`` is no leg joint);
    * lower leg: ``Leg``, ``LowerLeg``, ``Calf``, ``Shin``, ``Knee``, ``Tibia``, ``Shank``;
    * foot: ``Foot``, ``Ankle``;   toe: ``Toe``, ``Toes``, ``ToeBase``, ``Ball``;
    * hip (no side): ``Hips``, ``Hip``, ``Pelvis``, the deepest such joint above both upper
      legs; without one, the joint where the two legs meet.

    Each leg joint must lie below the one before it (of two candidates, the one nearer the
    root is taken). A **skeleton map**, a JSON object given with ``--skeleton-map MAP.json``,
    names any of them instead; the roles it leaves out are found by name. Its keys
    (:data:`MAP_KEYS`)::

        {"hip": "pelvis",
         "left_upper_leg": "thigh_l", "left_lower_leg": "calf_l", "left_foot": "foot_l", "left_toe": "ball_l",
         "right_upper_leg": "thigh_r", "right_lower_leg": "calf_r", "right_foot": "foot_r", "right_toe": "ball_r"}

    Joints above the hip (a chain down to it: Bandai-Namco-2's ``joint_Root``, Unreal's
    ``root``) are folded into it as :func:`~.datasets.clip_from_bvh` folds ``joint_Root``. A
    role that cannot be found (a skeleton without toes, say) is a :class:`DataError` naming the
    file, the role and the joints the file has; no joint is ever invented.

Frame rate (:func:`frame_step`)
    A file at ``k`` times 30 fps (60, 90, 120, ... within 1 %) keeps every ``k``-th frame
    (frames 0, k, 2k, ...); the files resampled are listed in the manifest and in a printed
    line. Any other rate (24, 25, 50 fps) is refused: resample such files first.

Split (:func:`parse_split_rule`, ``--split RULE``)
    The files are numbered 0, 1, ... in the sorted order of their paths inside the folder or
    zip (``/``-separated), skipped clips included, so that skipping one moves no other.

    * ``every:N`` (default ``every:10``): file ``i`` is test when ``i % N == N - 1`` (the
      10th, 20th, ... file by default), all others train;
    * ``regex:PATTERN``: the files whose path matches ``PATTERN`` (``re.search``) are test,
      e.g. ``regex:_\\d\\d0\\.bvh$`` for Bandai-Namco-2's takes divisible by 10;
    * ``none`` (or ``all-train``): every file is train.

Bones
    As for the named sets, a joint other than the root keeps its OFFSET: the study's skeletons
    have bones of fixed length, so position channels of other joints are not read. Where they
    move a joint away from its OFFSET (by more than :data:`MOVED_JOINT_CM`), the joints and how
    far are listed in the manifest and in a printed line.

Clips
    A clip's ``content`` is its file's stem without its trailing number and the separators
    (``_ - .`` and spaces) around it (``walk_03.bvh`` -> ``walk``; the whole stem when nothing
    else is left), ``take`` that number (0 without one), ``style`` ``""``, ``subject`` 0. A clip
    with no training window (``window`` frames, :data:`TRAINING_WINDOW` by default, need
    ``window + 1`` frames by the window rule of :class:`~.datasets.MotionData`) is skipped,
    listed in the manifest and in a printed line; when none is left, a :class:`DataError`.

The cache of such a set (``build/cache/bvh-*.pt``) is rebuilt when its files change, and when
the content of the skeleton map, the split rule, the window or the resampling rule changes
(:meth:`BVHOptions.cache_key`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motion_transition.conventions import FPS
from motion_transition.data.errors import DataError

LEG_ROLES = ("left_upper_leg", "left_lower_leg", "left_foot", "left_toe",
             "right_upper_leg", "right_lower_leg", "right_foot", "right_toe")
MAP_KEYS = ("hip",) + LEG_ROLES
DEFAULT_SPLIT = "every:10"
# The study's training window (TrainConfig.window; the data layer may not import training, so
# the number is repeated here and a test checks that the two agree).
TRAINING_WINDOW = 50
# How far a file's frame rate may be from a multiple of FPS: exporters round the Frame Time
# (0.0333333, 0.016667), which moves the rate by far less than this.
FRAME_RATE_TOLERANCE = 0.01
RESAMPLING_RULE = f"keep every k-th frame of a file at k x {FPS} fps (within {FRAME_RATE_TOLERANCE:.0%})"
# A non-root joint's position channels further than this (cm) from its OFFSET are reported.
MOVED_JOINT_CM = 0.1

# The words naming each leg part, in groups tried in order: a later group is read only where a
# side has no joint named by an earlier one.
LEG_PART_WORDS = {
    "upper_leg": (("upleg", "upperleg", "thigh", "femur", "legupper"), ("hip",)),
    "lower_leg": (("leg", "lowerleg", "calf", "shin", "knee", "tibia", "shank", "leglower"),),
    "foot": (("foot", "ankle"),),
    "toe": (("toe", "toes", "toebase", "toesbase", "ball"),),
}
HIP_WORDS = ("hips", "hip", "pelvis")
_KNOWN_WORDS = {w for groups in LEG_PART_WORDS.values() for group in groups for w in group} | set(HIP_WORDS)
_SIDE_WORDS = {"left": "left", "l": "left", "right": "right", "r": "right"}
# Upper-case runs before a capitalised word ("LHip" -> "L", "Hip"), words, upper-case runs, numbers.
_WORD = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def role_words(role: str) -> str:
    """``"left_upper_leg"`` -> ``"left upper leg"``: a role as messages say it."""
    return role.replace("_", " ")


# --- reading joint names ---------------------------------------------------------------------


def name_words(name: str) -> list[str]:
    """The words of a joint name, lower case, namespace dropped: ``"mixamorig:LeftToeBase"``
    -> ``["left", "toe", "base"]``, ``"LHipJoint"`` -> ``["l", "hip", "joint"]``,
    ``"Bip01 L Thigh"`` -> ``["bip", "01", "l", "thigh"]``."""
    bare = re.split(r"[:|]", name)[-1]
    return [w.lower() for w in _WORD.findall(bare)]


def side_and_part(name: str) -> tuple[str | None, str | None]:
    """(side, part word) of a joint name: side ``"left"``, ``"right"``, ``None`` (none named)
    or ``"both"``; the part word is the longest ending of the other words (numbers left out)
    that names a leg part or the hip, ``None`` when none does.
    ``"UpperLeg_L"`` -> ``("left", "upperleg")``, ``"LeftToe_End"`` -> ``("left", None)``."""
    sides, rest = set(), []
    for word in name_words(name):
        if word in _SIDE_WORDS:
            sides.add(_SIDE_WORDS[word])
            continue
        for side in ("left", "right"):
            if word.startswith(side) and len(word) > len(side):  # a name in one case: "leftupleg"
                sides.add(side)
                word = word[len(side):]
                break
        else:
            if word[:1] in ("l", "r") and word[1:] in _KNOWN_WORDS and word not in _KNOWN_WORDS:  # "LFOOT"
                sides.add(_SIDE_WORDS[word[0]])
                word = word[1:]
        if not word.isdigit():
            rest.append(word)
    side = None if not sides else sides.pop() if len(sides) == 1 else "both"
    endings = ("".join(rest[i:]) for i in range(len(rest)))  # longest first
    return side, next((e for e in endings if e in _KNOWN_WORDS), None)


def _depths(parents) -> np.ndarray:
    depth = np.zeros(len(parents), dtype=np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return depth


def _ancestors(joint: int, parents) -> list[int]:
    """The joints above ``joint``, nearest first."""
    chain = []
    while parents[joint] >= 0:
        joint = int(parents[joint])
        chain.append(joint)
    return chain


# --- the hip and the legs --------------------------------------------------------------------


@dataclass(frozen=True)
class LegJoints:
    """The hip and the leg joints of a skeleton, by name.

    hip      : the hip's name (joint 0 once the joints above it are folded into it).
    lower    : the 8 leg joints' names, in ``Skeleton.lower`` order (:data:`LEG_ROLES`).
    found_by : per role of :data:`MAP_KEYS`, how it was found: ``"skeleton map"``, ``"name"``
               or ``"where the legs meet"`` (the hip only).
    """

    hip: str
    lower: tuple[str, ...]
    found_by: tuple[str, ...]

    def as_map(self) -> dict:
        """The skeleton map that names these joints (:data:`MAP_KEYS` -> joint name)."""
        return dict(zip(MAP_KEYS, (self.hip,) + tuple(self.lower)))

    def describe(self) -> str:
        """One line: ``hip Hips; left LeftUpLeg > LeftLeg > ...; right ...``."""
        left, right = " > ".join(self.lower[:4]), " > ".join(self.lower[4:])
        how = sorted(set(self.found_by))
        return f"hip {self.hip}; left {left}; right {right} (found by {', '.join(how)})"


def _cannot_find(source: str, role: str, names, why: str, in_map: bool = False) -> DataError:
    """The error for a role not found (``in_map``: the skeleton map's entry for it is wrong)."""
    example = json.dumps({role: "<joint name>"})
    fix = "Correct its entry in the skeleton map" if in_map else "Pass --skeleton-map MAP.json naming it"
    return DataError(f"{source}: cannot find the {role_words(role)} joint: {why}. The file's joints: "
                     f"{', '.join(names)}. {fix}, e.g. {example} (keys: {', '.join(MAP_KEYS)})")


def _pick_part(role: str, below: int | None, parts, parents, depth, names, source: str) -> int:
    """The joint named as ``role`` (side and part) below ``below`` (any joint when ``None``):
    from the first word group with a candidate there, the one nearest the root."""
    side, part = role.split("_", 1)
    groups = LEG_PART_WORDS[part]
    named = []
    for group in groups:
        candidates = [j for j, (s, word) in enumerate(parts) if s == side and word in group]
        named += candidates
        if below is not None:
            candidates = [j for j in candidates if below in _ancestors(j, parents)]
        if candidates:
            nearest = min(depth[j] for j in candidates)
            chosen = [j for j in candidates if depth[j] == nearest]
            if len(chosen) > 1:
                raise _cannot_find(source, role, names, "several joints could be it ("
                                   + ", ".join(names[j] for j in chosen) + ")")
            return chosen[0]
    words = ", ".join(w for group in groups for w in group)
    if named:
        above = f"the {role_words(role.replace(part, _PREVIOUS_PART[part]))} {names[below]}"
        raise _cannot_find(source, role, names, f"{', '.join(names[j] for j in named)} is named like it but is "
                                                f"not below {above}")
    why = f"no {side} joint is named like one (the part words: {words})"
    if part == "toe":  # the one role a skeleton may truly lack: say so rather than suggest a stand-in
        why += "; the study needs a toe joint below each foot (an End Site is no joint)"
    raise _cannot_find(source, role, names, why)


_PREVIOUS_PART = {"lower_leg": "upper_leg", "foot": "lower_leg", "toe": "foot"}


def _pick_hip(upper_legs: list[int], parts, parents, depth) -> tuple[int, str]:
    """The deepest joint named like a hip above both upper legs, else the joint where they meet."""
    above_both = set(_ancestors(upper_legs[0], parents)) & set(_ancestors(upper_legs[1], parents))
    if not above_both:
        return upper_legs[0], "where the legs meet"  # one upper leg is the root: refused as a role taken twice
    named = [j for j in above_both if parts[j][0] is None and parts[j][1] in HIP_WORDS]
    if named:
        return max(named, key=lambda j: depth[j]), "name"
    return max(above_both, key=lambda j: depth[j]), "where the legs meet"


def find_leg_joints(names, parents, offsets, source: str, mapping: dict | None = None) -> LegJoints:
    """The hip and the 8 leg joints of a hierarchy (module docstring): by ``mapping`` (a
    skeleton map, :func:`read_skeleton_map`) where it names a role, by name otherwise.

    names (J,), parents (J,) with -1 for the root, offsets (J, 3) in file units; ``source``
    names the file in errors. Raises :class:`DataError` naming the file, the role and the joints
    when a role cannot be found, a mapped joint is missing or out of place, or the two upper
    legs coincide (the facing rule of :mod:`motion_transition.conventions` needs the line
    between them)."""
    names, parents = list(names), np.asarray(parents, dtype=np.int64)
    mapping = mapping or {}
    index = {n: j for j, n in enumerate(names)}
    for role, name in mapping.items():
        if name not in index:
            raise _cannot_find(source, role, names, f"the skeleton map names {name!r}, which the file does not have",
                               in_map=True)
    parts = [side_and_part(n) for n in names]
    depth = _depths(parents)
    chosen, found_by = {}, {}
    for side in ("left", "right"):
        below = None
        for role in LEG_ROLES[:4] if side == "left" else LEG_ROLES[4:]:
            if role in mapping:
                joint = index[mapping[role]]
                if below is not None and below not in _ancestors(joint, parents):
                    raise _cannot_find(source, role, names, f"the skeleton map's {mapping[role]} is not below "
                                                            f"{names[below]}, the joint above it in the leg", in_map=True)
                found_by[role] = "skeleton map"
            else:
                joint = _pick_part(role, below, parts, parents, depth, names, source)
                found_by[role] = "name"
            chosen[role] = below = joint
    upper_legs = [chosen["left_upper_leg"], chosen["right_upper_leg"]]
    if "hip" in mapping:
        hip, found_by["hip"] = index[mapping["hip"]], "skeleton map"
        if any(hip not in _ancestors(j, parents) for j in upper_legs):
            raise _cannot_find(source, "hip", names, f"the skeleton map's {mapping['hip']} is not above both upper legs",
                               in_map=True)
    else:
        hip, found_by["hip"] = _pick_hip(upper_legs, parts, parents, depth)
    legs = [chosen[r] for r in LEG_ROLES]
    if len(set(legs + [hip])) < len(MAP_KEYS):
        raise DataError(f"{source}: one joint stands for two roles ("
                        + ", ".join(f"{role_words(r)} {names[j]}" for r, j in zip(MAP_KEYS, [hip] + legs))
                        + "); pass --skeleton-map MAP.json naming each")
    lateral = np.asarray(offsets, dtype=np.float64)[upper_legs[0]] - np.asarray(offsets, dtype=np.float64)[upper_legs[1]]
    if not np.linalg.norm(lateral) > 0:
        raise DataError(f"{source}: the upper legs {names[upper_legs[0]]} and {names[upper_legs[1]]} have the same "
                        "OFFSET, so the line between them (the facing rule) is undefined; pass --skeleton-map "
                        "MAP.json naming upper legs that sit either side of the hip")
    return LegJoints(hip=names[hip], lower=tuple(names[j] for j in legs),
                     found_by=tuple(found_by[r] for r in MAP_KEYS))


def read_skeleton_map(path) -> dict[str, str]:
    """The skeleton map in the JSON file ``path``: an object whose keys are among
    :data:`MAP_KEYS` and whose values are joint names, each named once. ``None`` gives ``{}``.
    Raises :class:`DataError` naming the file."""
    if path is None:
        return {}
    text = _map_bytes(path)
    try:
        mapping = json.loads(text)
    except ValueError as err:
        raise DataError(f"--skeleton-map {path}: not valid JSON ({err})") from None
    if not isinstance(mapping, dict):
        raise DataError(f"--skeleton-map {path}: expected a JSON object with keys among {', '.join(MAP_KEYS)}")
    unknown = sorted(set(mapping) - set(MAP_KEYS))
    if unknown:
        raise DataError(f"--skeleton-map {path}: unknown keys {', '.join(unknown)}; the keys are {', '.join(MAP_KEYS)}")
    bad = [k for k, v in mapping.items() if not isinstance(v, str) or not v]
    if bad:
        raise DataError(f"--skeleton-map {path}: {', '.join(bad)} must name a joint (a non-empty string)")
    twice = sorted({v for v in mapping.values() if list(mapping.values()).count(v) > 1})
    if twice:
        raise DataError(f"--skeleton-map {path}: {', '.join(twice)} is given for two roles")
    return {k: mapping[k] for k in MAP_KEYS if k in mapping}


def _map_bytes(path) -> bytes:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise DataError(f"--skeleton-map {path}: no such file") from None
    except OSError as err:
        raise DataError(f"--skeleton-map {path}: cannot be read ({err.strerror or err})") from None


# --- frame rate ------------------------------------------------------------------------------


def frame_step(frame_time: float, source: str) -> int:
    """How many of a file's frames make one frame at :data:`~motion_transition.conventions.FPS`:
    1 at 30 fps, 2 at 60, 4 at 120 (within :data:`FRAME_RATE_TOLERANCE`); a :class:`DataError`
    naming the file and its rate for any other rate."""
    fps = 1.0 / frame_time
    step = round(fps / FPS)
    if step < 1 or abs(fps - step * FPS) > FRAME_RATE_TOLERANCE * step * FPS:
        raise DataError(f"{source}: {fps:.4g} fps (Frame Time {frame_time:g} s); the study works at {FPS} fps and "
                        f"resamples only files at a multiple of it (60, 90, 120 fps): convert this file to {FPS} fps first")
    return step


def at_study_rate(bvh, step: int):
    """``bvh`` (a :class:`~motion_transition.data.bvh.BVH`) with every ``step``-th frame of its
    motion kept (frames 0, step, 2 step, ...) and its Frame Time multiplied to match."""
    if step == 1:
        return bvh
    return dataclasses.replace(bvh, motion=bvh.motion[::step], frame_time=bvh.frame_time * step)


def offset_departures(bvh) -> dict[str, float]:
    """Joint name -> the largest distance (file units, per axis) by which a non-root joint's
    position channels leave its OFFSET, for the joints where it exceeds :data:`MOVED_JOINT_CM`."""
    motion, first, moved = np.asarray(bvh.motion), 0, {}
    for joint, channels in enumerate(bvh.channels):
        for i, channel in enumerate(channels):
            if joint > 0 and channel.endswith("position") and len(motion):
                departure = float(np.abs(motion[:, first + i] - bvh.offsets[joint]["XYZ".index(channel[0])]).max())
                if departure > MOVED_JOINT_CM:
                    moved[bvh.names[joint]] = max(departure, moved.get(bvh.names[joint], 0.0))
        first += len(channels)
    return moved


# --- the split -------------------------------------------------------------------------------


@dataclass(frozen=True)
class SplitRule:
    """Which files are test (module docstring). ``text`` is the rule's normal form
    (``every:10``, ``regex:PATTERN``, ``none``)."""

    text: str
    every: int = 0
    pattern: str | None = None

    def split_of(self, position: int, member: str) -> str:
        """``"train"`` or ``"test"`` for the file at ``position`` (0-based, in sorted path
        order) whose path inside the folder or zip is ``member``."""
        if self.every:
            return "test" if position % self.every == self.every - 1 else "train"
        if self.pattern is not None:
            return "test" if re.search(self.pattern, member) else "train"
        return "train"


SPLIT_RULE_FORMS = "every:N, regex:PATTERN or none"


def parse_split_rule(text: str | None) -> SplitRule:
    """The :class:`SplitRule` of ``--split`` text; ``None`` or ``""`` is :data:`DEFAULT_SPLIT`.
    A :class:`DataError` for anything else than the forms of :data:`SPLIT_RULE_FORMS`."""
    text = (text or DEFAULT_SPLIT).strip()
    kind, _, argument = text.partition(":")
    if text in ("none", "all-train"):
        return SplitRule("none")
    if kind == "every" and argument.strip().isdigit() and int(argument) >= 1:
        return SplitRule(f"every:{int(argument)}", every=int(argument))
    if kind == "regex" and argument:
        try:
            re.compile(argument)
        except re.error as err:
            raise DataError(f"--split {text!r}: not a regular expression ({err})") from None
        return SplitRule(text, pattern=argument)
    raise DataError(f"--split {text!r}: expected {SPLIT_RULE_FORMS} (every:N with N >= 1)")


_TRAILING_NUMBER = re.compile(r"^(?P<content>.*?)[\s_.-]*(?P<take>\d+)?[\s_.-]*$")


def clip_info(name: str, split: str) -> dict:
    """The clip fields of a file ``name`` (module docstring): ``walk_03.bvh`` ->
    content ``walk``, take 3, style ``""``, subject 0, and ``split``."""
    stem = name[:-len(".bvh")] if name.lower().endswith(".bvh") else name
    match = _TRAILING_NUMBER.match(stem)
    return {"content": match["content"] or stem, "style": "", "subject": 0,
            "take": int(match["take"]) if match["take"] else 0, "split": split}


# --- options, and what a build reports -------------------------------------------------------


@dataclass(frozen=True)
class BVHOptions:
    """How a ``bvh`` data set is read: ``skeleton_map`` (a JSON file, or ``None``), ``split``
    (a rule, :func:`parse_split_rule`), ``window`` (clips of ``window`` frames or fewer are
    skipped)."""

    skeleton_map: str | None = None
    split: str = DEFAULT_SPLIT
    window: int = TRAINING_WINDOW

    def cache_key(self) -> dict:
        """What a cache built with these options remembers of them, and must match to be used:
        the skeleton map's SHA-256 (its content, not its path), the split rule's normal form, the
        window and the resampling rule."""
        if not (isinstance(self.window, int) and self.window >= 1):
            raise DataError(f"the window must be a positive number of frames, not {self.window!r}")
        digest = None if self.skeleton_map is None else hashlib.sha256(_map_bytes(self.skeleton_map)).hexdigest()
        return {"skeleton_map_sha256": digest, "split": parse_split_rule(self.split).text, "window": self.window,
                "resampling": RESAMPLING_RULE}


def options_for(dataset: str, skeleton_map=None, split=None) -> BVHOptions | None:
    """The :class:`BVHOptions` of a command line's ``--skeleton-map`` and ``--split`` for
    ``dataset`` ``"bvh"``; ``None`` for the named data sets, for which a map or a rule other than
    the default is a :class:`DataError`."""
    if dataset != "bvh":
        # the default rule is what a notebook passes when none is chosen: no rule given
        if skeleton_map or (split and parse_split_rule(split).text != DEFAULT_SPLIT):
            raise DataError(f"--skeleton-map and --split are for --dataset bvh; {dataset} has its own skeleton "
                            "and split")
        return None
    return BVHOptions(skeleton_map=str(skeleton_map) if skeleton_map else None, split=split or DEFAULT_SPLIT)


def cache_key_changes(stored: dict | None, current: dict) -> list[str]:
    """What differs between the options key a cache was built with and the current one, in
    words (empty: none)."""
    stored = stored or {}
    what = {"skeleton_map_sha256": "the skeleton map changed", "window": "the window changed",
            "resampling": "the resampling rule changed"}
    changes = [f"the split rule changed ({stored.get('split')} -> {current['split']})"
               if key == "split" else what[key] for key in current if stored.get(key) != current[key]]
    return changes


def _count(n: int, noun: str) -> str:
    """``_count(1, "file")`` -> ``"1 file"``, ``_count(3, "file")`` -> ``"3 files"``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _shown(items: list[str], most: int = 8) -> str:
    """The first ``most`` of ``items``, and how many more the manifest lists."""
    more = f" and {len(items) - most} more (listed in the manifest)" if len(items) > most else ""
    return ", ".join(items[:most]) + more


@dataclass
class BuildReport:
    """What a ``bvh`` build did besides reading: the files it resampled and the clips it
    skipped (each a dict naming the file's path inside the folder or zip)."""

    resampled: list[dict] = field(default_factory=list)   # {"name", "fps", "keep_every"}
    skipped: list[dict] = field(default_factory=list)     # {"name", "frames"} (at 30 fps)
    moved_joints: dict = field(default_factory=dict)      # joint -> largest departure from its OFFSET

    def note_moved_joints(self, bvh) -> None:
        """Enter the joints whose position channels leave their OFFSET in ``bvh``."""
        for joint, departure in offset_departures(bvh).items():
            self.moved_joints[joint] = round(max(departure, self.moved_joints.get(joint, 0.0)), 3)

    def lines(self, window: int, split: str, test_clips: int) -> list[str]:
        """The printed lines: one per source rate resampled, one for the joints whose position
        channels were not read, one for the skipped clips, one when the split rule ``split``
        left no test clip (``test_clips`` is their number)."""
        lines = []
        for step in sorted({r["keep_every"] for r in self.resampled}):
            files = [r["name"] for r in self.resampled if r["keep_every"] == step]
            lines.append(f"bvh: {_count(len(files), 'file')} at {step * FPS} fps resampled to {FPS} fps (1 frame in "
                         f"{step} kept): {_shown(files)}")
        if self.moved_joints:
            joints = [f"{j} (by up to {d:g} cm)" for j, d in self.moved_joints.items()]
            lines.append(f"bvh: the position channels of {_count(len(joints), 'joint')} leave their OFFSET; the study keeps "
                         f"bones fixed and reads the OFFSET: {_shown(joints)}")
        if self.skipped:
            clips = [f"{s['name']} ({s['frames']} frames)" for s in self.skipped]
            lines.append(f"bvh: skipped {_count(len(clips), 'clip')} too short for a {window}-frame training window (a clip "
                         f"needs {window + 1} frames at {FPS} fps): {_shown(clips)}")
        if not test_clips:
            lines.append(f"bvh: the split rule {split} leaves no test clip (the benchmark scores test clips)")
        return lines

    def no_clip_left(self, data_path, window: int) -> DataError:
        """The error for a set whose every clip is too short."""
        longest = max(s["frames"] for s in self.skipped)
        return DataError(f"{data_path}: every clip is too short for a {window}-frame training window (a clip needs "
                         f"{window + 1} frames at {FPS} fps; the {len(self.skipped)} files have at most {longest})")

    def manifest(self, options: BVHOptions, legs: LegJoints) -> dict:
        """The manifest's ``bvh`` entry: the options as given, the joints found, the report."""
        return {"skeleton_map": options.skeleton_map, "split": parse_split_rule(options.split).text,
                "window": options.window, "joints": legs.as_map(),
                "found_by": dict(zip(MAP_KEYS, legs.found_by)), "resampled": self.resampled, "skipped": self.skipped,
                "moved_joints": self.moved_joints}
