"""Motion data sets: LaFAN1, Bandai-Namco-2, the project's synthetic set, and any folder of BVH
files of one skeleton (``bvh``: :mod:`motion_transition.data.generic_bvh`).

Each data set is built once from its BVH files into a cached tensor file (``build/cache``)
that carries a manifest (per source file its size and a content key, the code version); the
cache is rebuilt, saying what changed, when a source or the code that reads them changes, and
when the cache file cannot be read. A zip member's content key is the CRC-32 its zip records; a
file in a folder is keyed on size and modification time, with its SHA-256 as the fallback
when only the time changed. Builds of one cache take turns under a file lock. Splits and windows follow the spec (section 5):

* ``lafan1`` (and ``synthetic``, which has the LaFAN1 file layout): subjects 1-4 train,
  subject 5 test.
* ``bandai-namco-2``: the clips whose three-digit take number is divisible by 10 are the test
  split, all others train; ``joint_Root`` is folded into ``Hips`` (21 joints).
* ``bvh``: a rule (``--split``), by default every tenth file by sorted path is test; the hip
  and legs are found by name or from a skeleton map, joints above the hip folded into it, and
  files at 60 or 120 fps resampled to 30 (:mod:`motion_transition.data.generic_bvh`).

Windows use the LaFAN1 reference rule: a window starts at every multiple of ``offset`` while
``start + window < clip length`` (strictly less).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from motion_transition.data import bvh as bvh_io
from motion_transition.data import generic_bvh
from motion_transition.data import rotations as rot
from motion_transition.data.errors import DataError
from motion_transition.data.generic_bvh import BVHOptions
from motion_transition.data.skeleton import Skeleton, SkeletonError
from motion_transition.util import atomic

DATASETS = ("lafan1", "bandai-namco-2", "synthetic", "bvh")
LAFAN1_URL = "https://github.com/ubisoft/ubisoft-laforge-animation-dataset"
CACHE_FORMAT = 2
# Offsets of a data set's files must agree to this many cm, else the hierarchy "differs".
OFFSET_TOLERANCE_CM = 0.1


@dataclass
class MotionData:
    """All clips of a data set, concatenated along frames.

    local_quats    : (N, J, 4) float32 parent-relative rotations, w-first, sign-continuous.
    root_positions : (N, 3) float32 hip positions in cm.
    clip_starts    : (C + 1,) int64, clip ``c`` spans frames ``clip_starts[c]:clip_starts[c+1]``.
    clips          : per clip a dict: name, split ("train"/"test"), content, style, subject, take.
    """

    name: str
    skeleton: Skeleton
    local_quats: torch.Tensor
    root_positions: torch.Tensor
    clip_starts: np.ndarray
    clips: list[dict]
    manifest: dict = field(default_factory=dict)

    @property
    def num_clips(self) -> int:
        return len(self.clips)

    def clip_length(self, c: int) -> int:
        return int(self.clip_starts[c + 1] - self.clip_starts[c])

    def clip_frames(self, c: int) -> tuple[torch.Tensor, torch.Tensor]:
        s, e = self.clip_starts[c], self.clip_starts[c + 1]
        return self.local_quats[s:e], self.root_positions[s:e]

    def clip_indices(self, split: str | None = None) -> list[int]:
        return [c for c, info in enumerate(self.clips) if split is None or info["split"] == split]

    def window_starts(self, split: str, window: int, offset: int) -> list[tuple[int, int]]:
        """(clip, start frame) of every window of the split (LaFAN1 reference rule)."""
        starts = []
        for c in self.clip_indices(split):
            start = 0
            while start + window < self.clip_length(c):
                starts.append((c, start))
                start += offset
        return starts

    def windows(self, split: str, window: int, offset: int):
        """Stacked windows: (local_quats (W, window, J, 4), root_positions (W, window, 3),
        clip index per window (W,))."""
        starts = self.window_starts(split, window, offset)
        if not starts:
            return (torch.zeros(0, window, self.skeleton.num_joints, 4), torch.zeros(0, window, 3), np.zeros(0, np.int64))
        index = torch.as_tensor([self.clip_starts[c] + s for c, s in starts])[:, None] + torch.arange(window)
        clip_of = np.asarray([c for c, _ in starts], dtype=np.int64)
        return self.local_quats[index], self.root_positions[index], clip_of

    def summary(self) -> dict:
        lengths = np.diff(self.clip_starts)
        out = {"dataset": self.name, "clips": self.num_clips, "frames": int(lengths.sum()), "joints": self.skeleton.num_joints}
        for split in ("train", "test"):
            idx = self.clip_indices(split)
            out[f"{split}_clips"] = len(idx)
            out[f"{split}_frames"] = int(lengths[idx].sum()) if idx else 0
        if "bvh" in self.manifest:  # a generic set: what its build resampled and skipped
            out["resampled_clips"] = len(self.manifest["bvh"]["resampled"])
            out["skipped_clips"] = len(self.manifest["bvh"]["skipped"])
        return out


# --- reading one file ------------------------------------------------------------------------


def _folding_problem(parents: np.ndarray, above: int) -> int | None:
    """The first joint that keeps joints ``0 .. above - 1`` from being one chain down to joint
    ``above`` (a second child of one of them, or a broken link), ``None`` when they are."""
    for j in range(1, len(parents)):
        if (j <= above and parents[j] != j - 1) or (j > above and parents[j] < above):
            return j
    return None if len(parents) > above else len(parents)


def clip_from_bvh(bvh: bvh_io.BVH, fold_root: str | None, hip: str | None = None, lower_names=None):
    """Skeleton, local quats (F, J, 4) and root positions (F, 3) of one parsed file.

    Joints above the hip are folded into it (the hip's world transform is theirs composed with
    its own): ``fold_root`` when it is the file's root (Bandai-Namco-2's ``joint_Root``), or every
    joint above ``hip`` (a joint name; they must be a chain down to it). ``lower_names`` names the
    8 leg joints in ``Skeleton.lower`` order; ``None`` finds them among the known schemes.
    """
    quats, translations = bvh_io.local_transforms(bvh)
    names, parents, offsets = list(bvh.names), np.asarray(bvh.parents), np.asarray(bvh.offsets, dtype=np.float64)
    end_sites = dict(bvh.end_sites)
    if hip is not None:
        above = names.index(hip)
        what = f"the joints above the hip {hip} ({', '.join(names[:above])}) must form one chain down to it"
    else:
        above = 1 if fold_root is not None and names[0] == fold_root else 0
        what = f"{fold_root} must have exactly one child (the hip)"
    if above:
        problem = _folding_problem(parents, above)
        if problem is not None:
            where = f", but {names[problem]} hangs off {names[parents[problem]]}" if hip and problem < len(names) else ""
            raise DataError(f"{bvh.source}: {what} to be folded into it{where}")
        hip_q, hip_p = quats[:, 0], translations[:, 0]
        for j in range(1, above + 1):
            hip_p = hip_p + rot.quat_rotate(hip_q, translations[:, j])
            hip_q = rot.quat_mul(hip_q, quats[:, j])
        quats = np.concatenate((hip_q[:, None], quats[:, above + 1:]), axis=1)
        translations = np.concatenate((hip_p[:, None], translations[:, above + 1:]), axis=1)
        names, offsets = names[above:], offsets[above:].copy()
        parents = np.concatenate(([-1], parents[above + 1:] - above))
        end_sites = {j - above: v for j, v in end_sites.items() if j >= above}
    lower = [names.index(n) for n in lower_names] if lower_names is not None else []
    try:
        skeleton = Skeleton(names=names, parents=parents, offsets=offsets, lower=lower, end_sites=end_sites)
    except SkeletonError as err:
        raise DataError(f"{bvh.source}: {err}") from None
    quats = rot.quat_fix_sign(rot.quat_normalize(quats), 0)
    return skeleton, quats.astype(np.float32), translations[:, 0].astype(np.float32)


_LAFAN1_NAME = re.compile(r"^(?P<content>[A-Za-z]+?)(?P<take>\d*)_subject(?P<subject>\d+)\.bvh$", re.IGNORECASE)
_BANDAI_NAME = re.compile(r"^dataset-2_(?P<content>[a-z-]+)_(?P<style>[a-z]+)_(?P<take>\d{3})\.bvh$")


def _lafan1_info(name: str) -> dict:
    m = _LAFAN1_NAME.match(name)
    if not m:
        raise DataError(f"{name}: not a LaFAN1 file name (expected <action><take>_subject<N>.bvh)")
    subject = int(m["subject"])
    return {"content": m["content"].lower(), "style": "", "subject": subject, "take": int(m["take"] or 0),
            "split": "test" if subject == 5 else "train"}


def _bandai_info(name: str, labels: dict | None) -> dict:
    m = _BANDAI_NAME.match(name)
    if not m:
        raise DataError(f"{name}: not a Bandai-Namco-2 file name (expected dataset-2_<content>_<style>_<NNN>.bvh)")
    take = int(m["take"])
    info = {"content": m["content"], "style": m["style"], "subject": 0, "take": take,
            "split": "test" if take % 10 == 0 else "train"}
    if labels:
        info["content_id"] = labels.get("content")
        info["style_id"] = labels.get("style")
    return info


# The held-out-content split: whole content classes the model never trains on (a gait, a turn
# and a gesture of Bandai-Namco-2's ten), to tell users how it does on motion unlike its
# training set. The standard split stays the headline.
HELDOUT_CONTENT = {"bandai-namco-2": ("run", "walk-turn-left", "wave-both-hands")}


def with_heldout_content(data: "MotionData", classes=None) -> "MotionData":
    """The data set with the held-out-content split: ``train`` is the standard training clips
    of the other classes, ``test`` every clip (of either standard split) of ``classes``; the
    standard test clips of the other classes become ``unused``. ``classes`` defaults to
    :data:`HELDOUT_CONTENT` of the data set."""
    classes = tuple(classes if classes is not None else HELDOUT_CONTENT.get(data.name, ()))
    if not classes:
        raise DataError(f"{data.name}: no held-out content classes are defined (HELDOUT_CONTENT)")
    known = {c["content"] for c in data.clips}
    missing = sorted(set(classes) - known)
    if missing:
        raise DataError(f"{data.name}: held-out content classes {missing} are not in the data set ({sorted(known)})")
    clips = []
    for info in data.clips:
        info = dict(info)
        if info["content"] in classes:
            info["split"] = "test"
        elif info["split"] == "test":
            info["split"] = "unused"
        clips.append(info)
    return dataclasses.replace(data, clips=clips)


SPLITS = ("standard", "heldout-content")


def select_split(data: "MotionData", split: str) -> "MotionData":
    """``data`` with the named split: ``"standard"`` (the data set's own, as built) or
    ``"heldout-content"`` (:func:`with_heldout_content`). Applying it twice changes nothing."""
    if split == "standard":
        return data
    if split == "heldout-content":
        return with_heldout_content(data)
    raise DataError(f"split must be one of {', '.join(SPLITS)}, not {split!r}")


# --- building and caching --------------------------------------------------------------------


def _code_version(dataset: str) -> str:
    here = Path(__file__).parent
    digest = hashlib.sha256()
    # Everything that shapes a cached clip: the BVH reader, the skeleton and rotation maths, and
    # for a generic set the module that finds its legs, resamples and splits it.
    modules = sorted((here / "bvh").glob("*.py")) + [here / m for m in ("datasets.py", "skeleton.py", "rotations.py")]
    if dataset == "bvh":
        modules.append(here / "generic_bvh.py")
    for module in modules:
        digest.update(module.read_bytes())
    digest.update(str(CACHE_FORMAT).encode())
    return digest.hexdigest()[:16]


def _fingerprint(src: bvh_io.BVHSource, raw: bytes | None = None) -> dict:
    """What the cache remembers of one source file: its member path, size, content key and,
    when its bytes are at hand, their SHA-256."""
    entry = {"member": src.member, "size": int(src.size)}
    if src.crc32 is not None:
        entry["crc32"] = int(src.crc32)
    else:
        entry["mtime_ns"] = int(src.mtime_ns)
    if raw is not None:
        entry["sha256"] = hashlib.sha256(raw).hexdigest()
    return entry


def _source_changes(manifest: dict, sources, dataset: str, options_key: dict | None = None) -> list[str]:
    """How the sources differ from those a cache was built from (empty: the cache is current);
    for a ``bvh`` set, also how its options (``options_key``: :meth:`BVHOptions.cache_key`) do."""
    if manifest.get("code_version") != _code_version(dataset):
        return ["the code that reads the data changed"]
    if options_key is not None:
        option_changes = generic_bvh.cache_key_changes(manifest.get("bvh_options"), options_key)
        if option_changes:
            return option_changes
    stored = {f["member"]: f for f in manifest.get("files", [])}
    current = {src.member: src for src in sources}
    changes = [f"{m} was removed" for m in sorted(stored.keys() - current.keys())]
    changes += [f"{m} was added" for m in sorted(current.keys() - stored.keys())]
    for member in sorted(stored.keys() & current.keys()):
        old, src, now = stored[member], current[member], _fingerprint(current[member])
        if old["size"] != now["size"]:
            changes.append(f"{member} changed size ({old['size']} -> {now['size']} bytes)")
        elif "crc32" in now:
            if old.get("crc32") != now["crc32"]:
                changes.append(f"{member} changed content (CRC-32)")
        elif old.get("mtime_ns") != now["mtime_ns"]:
            # Touched, copied or edited in place at the same size: only the bytes can tell.
            if hashlib.sha256(src.read_bytes()).hexdigest() != old.get("sha256"):
                changes.append(f"{member} changed content (same size)")
    return changes


def _read_cache(cache: Path) -> tuple[dict | None, str]:
    """The stored cache dictionary, or ``None`` and why it cannot be used."""
    if not cache.is_file():
        return None, "is not a regular file"
    try:
        # Tensors and plain values only: a cache that names any other Python object (one an
        # older version wrote, or a planted file) is rebuilt, never unpickled.
        stored = torch.load(cache, weights_only=True)
    except Exception as err:  # truncated, zero bytes, foreign, unsafe: any of torch.load's failures
        return None, f"cannot be read safely ({type(err).__name__})"
    if not isinstance(stored, dict) or not isinstance(stored.get("manifest"), dict):
        return None, "is not a data-set cache"
    return stored, ""


def _list_sources(dataset: str, data_path: Path):
    if not data_path.exists():
        hint = f" Download lafan1.zip from {LAFAN1_URL} and pass its path." if dataset == "lafan1" else ""
        raise DataError(f"no data set at {data_path}: the path does not exist.{hint}")
    try:
        return bvh_io.list_bvh_sources(data_path)
    except bvh_io.BVHError as err:
        raise DataError(str(err)) from None


def _options_of(dataset: str, options: BVHOptions | None) -> BVHOptions | None:
    """The options a ``bvh`` set is read with (the defaults when ``None``); ``None`` for the
    named sets, to which options are an error."""
    if dataset == "bvh":
        return options if options is not None else BVHOptions()
    if options is not None:
        raise DataError(f"--skeleton-map and --split are for --dataset bvh, not {dataset}")
    return None


def _hierarchy_differs(name: str, joints: int, first_joints: int, first_name: str) -> DataError:
    return DataError(f"{name}: its hierarchy differs from the rest of the data set "
                     f"({joints} joints vs {first_joints} in {first_name})")


def _read_generic(parsed: bvh_io.BVH, legs: generic_bvh.LegJoints, report: generic_bvh.BuildReport, member: str):
    """Skeleton, local quats and root positions of one file of a ``bvh`` set, at 30 fps (a
    resampling is entered in ``report``)."""
    step = generic_bvh.frame_step(parsed.frame_time, parsed.source)
    if step > 1:
        report.resampled.append({"name": member, "fps": round(1.0 / parsed.frame_time, 3), "keep_every": step})
    report.note_moved_joints(parsed)
    return clip_from_bvh(generic_bvh.at_study_rate(parsed, step), None, hip=legs.hip, lower_names=legs.lower)


def build_motion_data(dataset: str, data_path: str | os.PathLike, progress=None,
                      options: BVHOptions | None = None) -> MotionData:
    """Read every BVH file of ``data_path`` (a folder or a zip) into one :class:`MotionData`.

    ``progress(done, total, note)``, when given, is called before each file and once at the end
    (a :class:`motion_transition.util.progress.Progress` prints it). ``options`` say how a
    ``bvh`` set is read (:class:`~motion_transition.data.generic_bvh.BVHOptions`, the defaults
    when ``None``); its build prints the joints it found and what it resampled and skipped."""
    if dataset not in DATASETS:
        raise DataError(f"unknown data set {dataset!r}; choose one of {', '.join(DATASETS)}")
    options = _options_of(dataset, options)
    data_path = Path(data_path)
    sources = _list_sources(dataset, data_path)
    fold_root = "joint_Root" if dataset == "bandai-namco-2" else None
    if options:
        options_key, split_rule = options.cache_key(), generic_bvh.parse_split_rule(options.split)
        mapping, legs, first, report = generic_bvh.read_skeleton_map(options.skeleton_map), None, None, generic_bvh.BuildReport()
    skeleton, all_quats, all_roots, clips, starts, fingerprints = None, [], [], [], [0], []
    for k, src in enumerate(sources):
        if progress:
            progress(k, len(sources), src.name)
        if dataset == "bandai-namco-2":
            info = _bandai_info(src.name, src.open_json_sibling())
        elif options:
            info = {"member": src.member, **generic_bvh.clip_info(src.name, split_rule.split_of(k, src.member))}
        else:
            info = _lafan1_info(src.name)
        raw = src.read_bytes()
        fingerprints.append(_fingerprint(src, raw))
        parsed = bvh_io.read_bvh_bytes(raw, src.source)
        if options:
            if first is None:
                first = parsed
                legs = generic_bvh.find_leg_joints(parsed.names, parsed.parents, parsed.offsets, parsed.source, mapping)
            elif parsed.names != first.names or not np.array_equal(parsed.parents, first.parents):
                raise _hierarchy_differs(src.name, len(parsed.names), len(first.names), sources[0].name)
            clip_skeleton, quats, roots = _read_generic(parsed, legs, report, src.member)
        else:
            clip_skeleton, quats, roots = clip_from_bvh(parsed, fold_root)
        if skeleton is None:
            skeleton = clip_skeleton
        elif not skeleton.same_hierarchy(clip_skeleton):
            raise _hierarchy_differs(src.name, len(clip_skeleton.names), len(skeleton.names), sources[0].name)
        elif np.abs(skeleton.offsets[1:] - clip_skeleton.offsets[1:]).max() > OFFSET_TOLERANCE_CM:
            worst = int(np.abs(skeleton.offsets[1:] - clip_skeleton.offsets[1:]).max(-1).argmax()) + 1
            raise DataError(f"{src.name}: the offset of joint {skeleton.names[worst]} differs from {sources[0].name}'s")
        if options and len(quats) <= options.window:
            report.skipped.append({"name": src.member, "frames": len(quats)})  # no training window in it
            continue
        if len(quats) < 2:
            raise DataError(f"{src.name}: a clip needs at least 2 frames, it has {len(quats)}")
        all_quats.append(quats)
        all_roots.append(roots)
        clips.append({"name": src.name, **info})
        starts.append(starts[-1] + len(quats))
    if progress:
        progress(len(sources), len(sources), "files read")
    manifest = {"dataset": dataset, "source": str(data_path.resolve()), "files": fingerprints,
                "code_version": _code_version(dataset)}
    if options:
        if not clips:
            raise report.no_clip_left(data_path, options.window)
        test_clips = sum(c["split"] == "test" for c in clips)
        for line in [f"bvh: {legs.describe()}"] + report.lines(options.window, split_rule.text, test_clips):
            print(line)
        manifest["bvh_options"], manifest["bvh"] = options_key, report.manifest(options, legs)
    return MotionData(
        name=dataset,
        skeleton=skeleton,
        local_quats=torch.from_numpy(np.concatenate(all_quats)),
        root_positions=torch.from_numpy(np.concatenate(all_roots)),
        clip_starts=np.asarray(starts, dtype=np.int64),
        clips=clips,
        manifest=manifest,
    )


def cache_path(dataset: str, data_path: str | os.PathLike, cache_dir: str | os.PathLike = "build/cache") -> Path:
    key = hashlib.sha256(str(Path(data_path).resolve()).encode()).hexdigest()[:10]
    return Path(cache_dir) / f"{dataset}-{key}.pt"


def check_cache_dir(cache_dir) -> None:
    """Refuse, in one line, a cache folder that cannot hold the cache: a path that is not a
    folder, or one inside something that is not (before any data is read)."""
    cache_dir = Path(cache_dir)
    for place in (cache_dir, *cache_dir.parents):
        if place.exists() or place.is_symlink():
            if not place.is_dir():
                what = "a symlink loop or broken link" if place.is_symlink() and not place.exists() else "not a folder"
                raise DataError(f"the cache folder {cache_dir} cannot be used: {place} is {what}")
            problem = atomic.creation_problem(place)  # root passes os.access, not a read-only mount
            if problem:
                raise DataError(f"the cache folder {cache_dir} cannot be written: {place} ({problem})")
            return


def load_motion_data(dataset: str, data_path: str | os.PathLike, cache_dir: str | os.PathLike = "build/cache",
                     rebuild: bool = False, verbose: bool = False, progress=None,
                     options: BVHOptions | None = None) -> MotionData:
    """The data set from its cache, (re)built from the sources when missing or stale
    (``progress`` and ``options``: see :func:`build_motion_data`; ``verbose`` prints a progress
    line every few seconds of a build when none is given). A ``bvh`` cache is stale, too, when
    its options differ (:meth:`~motion_transition.data.generic_bvh.BVHOptions.cache_key`).

    ``synthetic`` is generated into ``data_path`` first when that folder does not exist.
    """
    data_path = Path(data_path)
    options = _options_of(dataset, options)
    check_cache_dir(cache_dir)
    cache = cache_path(dataset, data_path, cache_dir)
    manifest_path = cache.with_suffix(".manifest.json")
    with atomic.exclusive(cache.with_suffix(".lock")):
        if dataset == "synthetic" and not data_path.exists():
            from motion_transition.data.synthetic import generate_synthetic

            generate_synthetic(data_path)
        for stranded in atomic.remove_stranded(cache) + atomic.remove_stranded(manifest_path):
            print(f"removed {stranded}, left by an interrupted cache build")
        sources = _list_sources(dataset, data_path)
        if cache.exists() and not rebuild:
            stored, problem = _read_cache(cache)
            if stored is not None:
                changes = _source_changes(stored["manifest"], sources, dataset, options and options.cache_key())
                if not changes:
                    return _from_stored(stored)
                problem = "is stale: " + "; ".join(changes[:5]) + (f"; {len(changes) - 5} more" if len(changes) > 5 else "")
            print(f"cache {cache} {problem}; rebuilding")
        t0 = time.perf_counter()
        if progress is None and verbose:
            from motion_transition.util.progress import Progress

            progress = Progress(f"building the {dataset} cache", len(sources))
        data = build_motion_data(dataset, data_path, progress=progress, options=options)
        data.manifest["build_seconds"] = round(time.perf_counter() - t0, 2)
        data.manifest["built_at"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        atomic.torch_save(_to_stored(data), cache)
        atomic.write_text(manifest_path, json.dumps({**data.manifest, "summary": data.summary()}, indent=1))
    if verbose:
        print(f"built {dataset} from {data_path} in {data.manifest['build_seconds']} s -> {cache}")
    return data


def _to_stored(data: MotionData) -> dict:
    return {"name": data.name, "skeleton": data.skeleton.to_dict(), "local_quats": data.local_quats,
            "root_positions": data.root_positions, "clip_starts": torch.from_numpy(np.asarray(data.clip_starts)),
            "clips": data.clips,
            "manifest": data.manifest}


def _from_stored(d: dict) -> MotionData:
    return MotionData(name=d["name"], skeleton=Skeleton.from_dict(d["skeleton"]), local_quats=d["local_quats"],
                      root_positions=d["root_positions"], clip_starts=np.asarray(d["clip_starts"], dtype=np.int64), clips=d["clips"],
                      manifest=d["manifest"])
