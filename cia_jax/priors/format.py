"""The priors file format (docs/design.md, "Priors format"): a `Priors` pytree, validation, I/O, padding.

One `.npz` file holds the learnable priors of one video. Every contract violation is refused
with a `PriorsError` whose message is one line naming the file, the key and what was wrong.
Nothing is silently repaired or dropped.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

# Keys every file must hold, with their trailing shapes (None = any size > 0).
REQUIRED = {
    "wrist_pos": (3,),
    "wrist_rot": (3,),
    "keypoints_2d": (None, 2),
    "contact": (),
    "object_box": (4,),
}
OPTIONAL = {
    "object_feat": (None,),
    "body_pose": (21, 3),
    "global_orient": (3,),
    "phase": (),
}
META = ("task", "source", "fps")
ARRAY_KEYS = tuple(REQUIRED) + tuple(OPTIONAL)


class PriorsError(ValueError):
    """A priors file or array set breaks the format contract (one-line message)."""


@struct.dataclass
class Priors:
    """Learnable priors of one video (`[T, ...]`) or a padded batch (`[B, T, ...]`).

    Attributes:
      wrist_pos: `[T, 3]` wrist (robot: tcp) position relative to the anchor, metres; the anchor
        is the pelvis for humans (root rotation zeroed) and the robot origin for the robot.
      wrist_rot: `[T, 3]` wrist rotation relative to the anchor, axis-angle, radians.
      keypoints_2d: `[T, K, 2]` image keypoints normalised to [0, 1]; index 0 is the wrist.
      contact: `[T]` hand-object contact in [0, 1].
      object_box: `[T, 4]` object box x1, y1, x2, y2 normalised to [0, 1].
      mask: `[T]` bool, True on real frames, False on padding.
      object_feat: `[T, F]` optional appearance features of the object crop.
      body_pose: `[T, 21, 3]` optional SMPL-X body pose, axis-angle.
      global_orient: `[T, 3]` optional SMPL-X root orientation, axis-angle.
      phase: `[T]` optional int phase labels (evaluation only; -1 on padding).
    """

    wrist_pos: jax.Array
    wrist_rot: jax.Array
    keypoints_2d: jax.Array
    contact: jax.Array
    object_box: jax.Array
    mask: jax.Array
    object_feat: jax.Array | None = None
    body_pose: jax.Array | None = None
    global_orient: jax.Array | None = None
    phase: jax.Array | None = None

    @property
    def length(self) -> int:
        """Number of (padded) frames."""
        return self.wrist_pos.shape[-2]

    def action_traj(self) -> jax.Array:
        """`[..., T, 7]` action prior: wrist position, axis-angle rotation, contact (gripper)."""
        return jnp.concatenate([self.wrist_pos, self.wrist_rot, self.contact[..., None]], axis=-1)


def _fail(where: str, key: str, what: str) -> None:
    raise PriorsError(f"{where}: key '{key}': {what}")


def validate_arrays(arrays: dict, where: str = "<arrays>") -> int:
    """Checks a dict of numpy arrays against the contract; returns the number of frames T.

    Raises:
      PriorsError: naming `where` and the offending key.
    """
    for key in REQUIRED:
        if key not in arrays:
            _fail(where, key, "missing")
    length = None
    for key, tail in {**REQUIRED, **OPTIONAL}.items():
        if key not in arrays:
            continue
        a = np.asarray(arrays[key])
        if key == "phase":
            if not np.issubdtype(a.dtype, np.integer):
                _fail(where, key, f"dtype {a.dtype}, expected an integer dtype")
        elif not np.issubdtype(a.dtype, np.floating):
            _fail(where, key, f"dtype {a.dtype}, expected a float dtype")
        if a.ndim != 1 + len(tail) or any(
            t is not None and s != t for s, t in zip(a.shape[1:], tail, strict=False)
        ):
            want = "[T" + "".join(f",{'*' if t is None else t}" for t in tail) + "]"
            _fail(where, key, f"shape {list(a.shape)}, expected {want}")
        if any(s == 0 for s in a.shape[1:]):
            _fail(where, key, f"shape {list(a.shape)} has an empty axis")
        if a.shape[0] == 0:
            _fail(where, key, "empty sequence (T = 0)")
        if length is None:
            length = a.shape[0]
        elif a.shape[0] != length:
            _fail(where, key, f"length {a.shape[0]} differs from wrist_pos length {length}")
        if np.issubdtype(a.dtype, np.floating) and not np.all(np.isfinite(a)):
            bad = int(np.argmax(~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)))
            _fail(where, key, f"non-finite value (NaN or inf) at frame {bad}")
    contact = np.asarray(arrays["contact"])
    if np.any((contact < 0) | (contact > 1)):
        _fail(
            where,
            "contact",
            f"values outside [0,1] (min {contact.min():.3g}, max {contact.max():.3g})",
        )
    box = np.asarray(arrays["object_box"])
    if np.any((box < 0) | (box > 1)):
        _fail(
            where, "object_box", f"values outside [0,1] (min {box.min():.3g}, max {box.max():.3g})"
        )
    if np.any(box[:, 2] < box[:, 0]) or np.any(box[:, 3] < box[:, 1]):
        bad = int(np.argmax((box[:, 2] < box[:, 0]) | (box[:, 3] < box[:, 1])))
        _fail(where, "object_box", f"x2 < x1 or y2 < y1 at frame {bad}")
    kp = np.asarray(arrays["keypoints_2d"])
    if np.any((kp < 0) | (kp > 1)):
        _fail(where, "keypoints_2d", "values outside [0,1] (keypoints are normalised image coords)")
    return int(length)


def _put(tree):
    """A copying host -> device transfer of numpy arrays (`jnp.asarray` / `jnp.array` compile a
    copy for every new shape in jax 0.10: ~25 ms per video length on 2 cores)."""
    return jax.tree.map(lambda x: jax.device_put(x, may_alias=False), tree)


def priors_from_arrays(arrays: dict, where: str = "<arrays>") -> Priors:
    """Validates a dict of arrays and builds an unpadded `Priors` (float32, mask all True)."""
    length = validate_arrays(arrays, where)
    f32 = lambda k: _put(np.asarray(arrays[k], np.float32)) if k in arrays else None
    return Priors(
        wrist_pos=f32("wrist_pos"),
        wrist_rot=f32("wrist_rot"),
        keypoints_2d=f32("keypoints_2d"),
        contact=f32("contact"),
        object_box=f32("object_box"),
        mask=_put(np.ones((length,), bool)),
        object_feat=f32("object_feat"),
        body_pose=f32("body_pose"),
        global_orient=f32("global_orient"),
        phase=_put(np.asarray(arrays["phase"], np.int32)) if "phase" in arrays else None,
    )


def read_npz(path: str | os.PathLike) -> dict:
    """Reads every array of an npz file into memory; unreadable files raise `PriorsError`."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise PriorsError(f"{path}: file not found") from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise PriorsError(f"{path}: unreadable or truncated npz ({msg})") from None


def load_priors(path: str | os.PathLike) -> tuple[Priors, dict]:
    """Loads and validates one priors file.

    Returns:
      `(priors, meta)`: an unpadded `Priors` with `[T, ...]` arrays and the metadata dict
      (`task`, `source`, `fps` where present, as Python scalars).
    """
    arrays = read_npz(path)
    priors = priors_from_arrays(arrays, str(path))
    meta = {k: arrays[k].item() for k in META if k in arrays}
    return priors, meta


def save_priors(path: str | os.PathLike, priors: Priors | dict, **meta) -> Path:
    """Validates and writes one priors file atomically (temp file + rename); never half-written.

    Args:
      path: destination `.npz`.
      priors: an unpadded `Priors` (padding is dropped by its mask) or a dict of arrays.
      **meta: scalar metadata such as `task`, `source`, `fps`.
    """
    path = Path(path)
    if isinstance(priors, Priors):
        m = np.asarray(priors.mask)
        arrays = {
            k: np.asarray(getattr(priors, k))[m]
            for k in ARRAY_KEYS
            if getattr(priors, k) is not None
        }
    else:
        arrays = {k: np.asarray(v) for k, v in priors.items()}
    validate_arrays(arrays, str(path))
    for k, v in meta.items():
        if k not in META:
            raise PriorsError(f"{path}: key '{k}': unknown metadata key (expected one of {META})")
        arrays[k] = np.asarray(v)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".npz.tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_folder(folder: str | os.PathLike) -> tuple[list[Priors], list[dict], list[Path]]:
    """Loads and validates every `*.npz` in a folder (sorted by name) before returning any.

    Raises:
      PriorsError: for the first bad file (naming it), or a folder with no priors files.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise PriorsError(f"{folder}: not a directory")
    paths = sorted(folder.glob("*.npz"))
    if not paths:
        raise PriorsError(f"{folder}: no .npz priors files")
    loaded = [load_priors(p) for p in paths]
    return [p for p, _ in loaded], [m for _, m in loaded], paths


def _pad_np(priors: Priors, length: int) -> dict:
    """numpy arrays of `priors` padded to `length` frames (host side: `jnp.pad` would compile
    once per video length)."""
    t = priors.length
    if length < t:
        raise PriorsError(f"pad_priors: length {length} is shorter than the sequence ({t} frames)")

    def pad(x, fill=None):
        if x is None:
            return None
        x = np.asarray(x)
        widths = [(0, length - t)] + [(0, 0)] * (x.ndim - 1)
        if fill is None:
            return np.pad(x, widths, mode="edge")
        return np.pad(x, widths, constant_values=fill)

    return dict(
        wrist_pos=pad(priors.wrist_pos),
        wrist_rot=pad(priors.wrist_rot),
        keypoints_2d=pad(priors.keypoints_2d),
        contact=pad(priors.contact),
        object_box=pad(priors.object_box),
        mask=pad(priors.mask, False),
        object_feat=pad(priors.object_feat),
        body_pose=pad(priors.body_pose),
        global_orient=pad(priors.global_orient),
        phase=pad(priors.phase, -1),
    )


def pad_priors(priors: Priors, length: int) -> Priors:
    """Pads (or refuses to truncate) one unpadded `Priors` to `length` frames.

    Padding repeats the last frame (so features stay in range) and sets `mask` False there;
    `phase` is padded with -1. Host side (numpy), one transfer.
    """
    return Priors(**_put(_pad_np(priors, length)))


def pad_batch(items: Sequence[Priors], length: int | None = None) -> Priors:
    """Stacks videos of different lengths into one `[B, T, ...]` batch with masks.

    Optional fields are kept only when every item has them (with equal trailing shapes);
    otherwise they are refused, so that nothing is silently dropped.

    Args:
      items: unpadded `Priors`.
      length: padded length; defaults to the longest item.
    """
    if not items:
        raise PriorsError("pad_batch: no items")
    length = max(p.length for p in items) if length is None else length
    for key in ARRAY_KEYS:
        have = [getattr(p, key) is not None for p in items]
        if any(have) and not all(have):
            raise PriorsError(f"pad_batch: key '{key}': present in some videos but not all")
    keys = {k for k in ("keypoints_2d", "object_feat") if getattr(items[0], k) is not None}
    for k in keys:
        shapes = {getattr(p, k).shape[1:] for p in items}
        if len(shapes) > 1:
            raise PriorsError(f"pad_batch: key '{k}': trailing shapes differ {sorted(shapes)}")
    padded = [_pad_np(p, length) for p in items]
    stacked = {
        k: None if padded[0][k] is None else np.stack([d[k] for d in padded]) for k in padded[0]
    }
    return Priors(**_put(stacked))


def select_keypoints(priors: Priors, k: int) -> Priors:
    """Keeps the first `k` 2D keypoints (k = 1: the wrist only, as robot priors have)."""
    return priors.replace(keypoints_2d=priors.keypoints_2d[..., :k, :])
