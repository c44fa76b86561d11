"""Rigid transforms named by their frames: transform files and a small frame graph.

A *transform file* (JSON, or TOML for ``.toml``) names each transform by its frames, so its
direction cannot be misread: the key ``T_<a>_<b>`` holds the transform that maps points expressed
in frame ``b`` into frame ``a`` (``p_a = T_a_b · p_b``; equivalently the pose of ``b`` in ``a``).
Frame names are tadreamer's: ``cam``, ``start``, ``world``, ``sensor``. A value is either a 4×4
matrix (nested lists, row-major, last row 0 0 0 1) or a table with ``translation`` [x, y, z] (m)
and one of ``quaternion_xyzw`` (ROS order), ``quaternion_wxyz`` or ``rotation`` (3×3)::

    {"T_cam_sensor": {"translation": [0.0, -0.06, -0.02], "quaternion_xyzw": [0, 0, 0, 1]}}

    [T_world_start]                      # TOML
    translation = [1.0, 2.0, 0.3]
    quaternion_wxyz = [0.7071068, 0, 0, 0.7071068]

Other keys are ignored, so an ``observation.json`` (which holds ``T_start_sensor``,
``T_world_start`` and ``T_cam_sensor``) is itself a transform file.

:class:`TransformGraph` joins frames by such transforms and chains them: ``lookup("a", "c")``
composes ``T_a_b · T_b_c`` along the path. A transform that closes a loop must agree with the
path already there (it is checked, not silently preferred). The graph serves any frame names:
the tadreamer frames of a file, or ROS frame_ids from ``/tf_static``.
"""

from __future__ import annotations

import itertools
import json
import re
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.frames import (
    FloatArray,
    Frame,
    as_rotation,
    invert_transform,
    make_transform,
    rotation_from_quaternion,
)
from tadreamer.io.tomlfile import parse_toml, read_text_file

__all__ = [
    "TRANSFORM_KEY",
    "NamedTransform",
    "TransformGraph",
    "interpolate_pose",
    "read_transform_file",
    "transform_from_value",
    "transform_key",
    "transforms_from_mapping",
]

_FRAMES = "|".join(f.value for f in Frame)
#: ``T_<target>_<source>`` with tadreamer frame names.
TRANSFORM_KEY = re.compile(rf"^T_({_FRAMES})_({_FRAMES})$")
#: A user's 4×4 may be rounded (printed to 4–6 decimals); it is re-orthonormalised if this close.
ROTATION_TOLERANCE = 1e-4
#: Two routes between the same frames must agree this well (m, and rad for the rotation).
CONSISTENCY_TOLERANCE = 1e-6


def transform_key(target: str | Frame, source: str | Frame) -> str:
    """The file key of ``T_target_source``."""
    return f"T_{Frame(target).value}_{Frame(source).value}"


@dataclass(frozen=True, eq=False)
class NamedTransform:
    """``T_target_source`` (4×4): maps points in ``source`` into ``target``; ``origin`` says where
    it came from (a file and key, a ROS topic, …) so errors and records can name it."""

    target: str
    source: str
    matrix: FloatArray
    origin: str = ""

    @property
    def name(self) -> str:
        return f"T_{self.target}_{self.source}"

    def inverse(self) -> NamedTransform:
        return NamedTransform(self.source, self.target, invert_transform(self.matrix), self.origin)


def _nearest_rotation(R: FloatArray) -> FloatArray:
    """The rotation closest to ``R`` (SVD projection), for matrices rounded by their writer."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return U @ D @ Vt


def _floats(value: Any, shape: tuple[int, ...], what: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValidationError(f"{what} must be numbers with shape {shape}, but got {value!r}") from None
    if arr.shape != shape:
        raise ValidationError(f"{what} must have shape {shape}, but got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"{what} contains non-finite values")
    return arr


def transform_from_value(value: Any, name: str = "transform") -> FloatArray:
    """A 4×4 rigid transform from a 4×4 list or a translation + rotation table (see module doc).

    Raises ValidationError naming ``name`` and the problem (shape, an improper rotation, a zero
    quaternion, an ambiguous ``quaternion`` key, …).
    """
    if isinstance(value, Mapping):
        keys = set(value)
        if "quaternion" in keys:
            raise ValidationError(
                f"{name}: say the quaternion order: 'quaternion_xyzw' (ROS) or 'quaternion_wxyz'"
            )
        rotations = keys & {"quaternion_xyzw", "quaternion_wxyz", "rotation"}
        if len(rotations) > 1:
            raise ValidationError(f"{name}: give one of {sorted(rotations)}, not several")
        unknown = keys - {"translation", "quaternion_xyzw", "quaternion_wxyz", "rotation"}
        if unknown:
            raise ValidationError(
                f"{name}: unknown key(s) {sorted(unknown)}; expected 'translation' and one of "
                "'quaternion_xyzw', 'quaternion_wxyz', 'rotation'"
            )
        t = _floats(value.get("translation", [0.0, 0.0, 0.0]), (3,), f"{name} translation")
        if "quaternion_xyzw" in keys:
            q = _floats(value["quaternion_xyzw"], (4,), f"{name} quaternion_xyzw")
        elif "quaternion_wxyz" in keys:
            q = np.roll(_floats(value["quaternion_wxyz"], (4,), f"{name} quaternion_wxyz"), -1)
        else:
            q = None
        if q is not None:
            if np.linalg.norm(q) < 1e-9:
                raise ValidationError(f"{name}: the quaternion is zero")
            R = rotation_from_quaternion(q)
        elif "rotation" in keys:
            R = _checked_rotation(_floats(value["rotation"], (3, 3), f"{name} rotation"), name)
        else:
            R = np.eye(3)
        return make_transform(R, t)
    T = _floats(value, (4, 4), name)
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValidationError(f"{name}: the last row must be [0, 0, 0, 1], but got {T[3].tolist()}")
    return make_transform(_checked_rotation(T[:3, :3], name), T[:3, 3])


def _checked_rotation(R: FloatArray, name: str) -> FloatArray:
    as_rotation(R, f"{name} rotation block", atol=ROTATION_TOLERANCE)
    return _nearest_rotation(R)


def transforms_from_mapping(data: Mapping[str, Any], origin: str = "") -> list[NamedTransform]:
    """Every ``T_<a>_<b>`` entry of ``data`` (other keys ignored), in file order."""
    found = []
    for key, value in data.items():
        match = TRANSFORM_KEY.match(str(key))
        if match is None:
            continue
        target, source = match.groups()
        if target == source:
            raise ValidationError(f"{key}: a transform from a frame to itself means nothing")
        where = f"{origin}:{key}" if origin else key
        found.append(NamedTransform(target, source, transform_from_value(value, key), where))
    return found


def read_transform_file(path: str | Path) -> list[NamedTransform]:
    """The ``T_<a>_<b>`` transforms of a JSON (or ``.toml``) file; a folder means its
    ``observation.json``. Errors name the file; a file without any such key is an error."""
    p = Path(path)
    if p.is_dir():
        p = p / "observation.json"
    text = read_text_file(p, "file")  # a folder was turned into its observation.json above
    if p.suffix.lower() == ".toml":
        data: Any = parse_toml(p, text)
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputFileError(
                p, f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
            ) from None
    if not isinstance(data, Mapping):
        raise InputFileError(p, "expected an object/table with T_<a>_<b> keys")
    try:
        found = transforms_from_mapping(data, str(p))
    except ValidationError as exc:
        raise InputFileError(p, str(exc)) from None
    if not found:
        example = "T_cam_sensor, T_world_start"
        raise InputFileError(
            p,
            f"holds no transform: expected keys T_<a>_<b> with frames {_FRAMES.replace('|', ', ')} "
            f"(e.g. {example})",
        )
    return found


class TransformGraph:
    """Frames joined by rigid transforms; :meth:`lookup` chains them along the connecting path."""

    def __init__(self) -> None:
        self._edges: dict[str, dict[str, FloatArray]] = {}
        self._added: list[NamedTransform] = []

    def __contains__(self, frame: object) -> bool:
        return frame in self._edges

    @property
    def frames(self) -> tuple[str, ...]:
        return tuple(sorted(self._edges))

    @property
    def transforms(self) -> tuple[NamedTransform, ...]:
        """The transforms that joined frames, as they were added (consistent duplicates left out)."""
        return tuple(self._added)

    def add(self, transform: NamedTransform) -> None:
        """Join ``transform.source`` to ``transform.target``.

        If the two frames are already connected, the new transform must agree with the chain
        between them (within :data:`CONSISTENCY_TOLERANCE`); it then adds nothing. Otherwise a
        ValidationError names both.
        """
        a, b = transform.target, transform.source
        if a == b:
            raise ValidationError(f"{transform.name} ({transform.origin}): a frame cannot map to itself")
        route = self.path(a, b)
        if route is not None:
            existing = self.lookup(a, b)
            dt = float(np.linalg.norm(existing[:3, 3] - transform.matrix[:3, 3]))
            cos = (np.trace(existing[:3, :3].T @ transform.matrix[:3, :3]) - 1.0) / 2.0
            dr = float(np.arccos(np.clip(cos, -1.0, 1.0)))
            if dt > CONSISTENCY_TOLERANCE or dr > CONSISTENCY_TOLERANCE:
                where = f" ({transform.origin})" if transform.origin else ""
                raise ValidationError(
                    f"{transform.name}{where} contradicts the chain {' → '.join(route)} already "
                    f"known: they differ by {dt:.3g} m and {np.degrees(dr):.3g}°"
                )
            return
        self._edges.setdefault(a, {})[b] = transform.matrix
        self._edges.setdefault(b, {})[a] = invert_transform(transform.matrix)
        self._added.append(transform)

    def add_matrix(self, target: str, source: str, T_target_source: ArrayLike, origin: str = "") -> None:
        self.add(NamedTransform(target, source, np.asarray(T_target_source, dtype=np.float64), origin))

    def path(self, target: str, source: str) -> list[str] | None:
        """Frames from ``target`` to ``source`` (both included), or None when not connected."""
        if target not in self._edges or source not in self._edges:
            return None
        previous: dict[str, str | None] = {target: None}
        queue = deque([target])
        while queue:
            frame = queue.popleft()
            if frame == source:
                route = [frame]
                while (step := previous[route[-1]]) is not None:
                    route.append(step)
                return route[::-1]
            for neighbour in self._edges[frame]:
                if neighbour not in previous:
                    previous[neighbour] = frame
                    queue.append(neighbour)
        return None

    def lookup(self, target: str, source: str) -> FloatArray:
        """``T_target_source`` composed along the path; ValidationError when there is none."""
        if target == source:
            return np.eye(4)
        route = self.path(target, source)
        if route is None:
            missing = [f for f in (target, source) if f not in self._edges]
            known = ", ".join(self.frames) or "none"
            why = f"{' and '.join(map(repr, missing))} not among" if missing else "not connected in"
            raise ValidationError(
                f"no transform from {source!r} to {target!r}: {why} the known frames ({known})"
            )
        T = np.eye(4)
        for a, b in itertools.pairwise(route):
            T = T @ self._edges[a][b]
        return T

    def connected(self, a: str, b: str) -> bool:
        return a == b or self.path(a, b) is not None


def interpolate_pose(stamps_ns: ArrayLike, poses: ArrayLike, stamp_ns: int) -> tuple[FloatArray, float]:
    """The pose of a track at ``stamp_ns`` and how far (s) that stamp lies outside the track.

    ``stamps_ns`` (N,) ascending, ``poses`` (N, 4, 4). Inside the track the position is linear
    and the rotation spherical-linear between the two samples around the stamp (gap 0); outside
    it the nearest end sample is returned with the gap to it, and the caller decides whether that
    is close enough.
    """
    from scipy.spatial.transform import Rotation

    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    T = np.asarray(poses, dtype=np.float64)
    if len(stamps) == 0 or T.shape != (len(stamps), 4, 4):
        raise ValidationError(
            f"a pose track needs N stamps and (N, 4, 4) poses, but got {len(stamps)} and {T.shape}"
        )
    if np.any(np.diff(stamps) < 0):
        raise ValidationError("pose track stamps must be ascending")
    if stamp_ns <= stamps[0]:
        return T[0].copy(), float(stamps[0] - stamp_ns) / 1e9
    if stamp_ns >= stamps[-1]:
        return T[-1].copy(), float(stamp_ns - stamps[-1]) / 1e9
    i = int(np.searchsorted(stamps, stamp_ns, side="right"))
    a, b = T[i - 1], T[i]
    alpha = float(stamp_ns - stamps[i - 1]) / float(stamps[i] - stamps[i - 1])
    R0, R1 = Rotation.from_matrix(a[:3, :3]), Rotation.from_matrix(b[:3, :3])
    R = R0 * Rotation.from_rotvec(alpha * (R0.inv() * R1).as_rotvec())
    return make_transform(R.as_matrix(), (1.0 - alpha) * a[:3, 3] + alpha * b[:3, 3]), 0.0
