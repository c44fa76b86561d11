"""Point-cloud files: PLY (binary/ascii), PCD (ascii/binary/binary_compressed), NPY, NPZ.

Readers are chosen by suffix. Attributes survive a round trip: ``rgb`` ↔ PLY red/green/blue and
PCD packed ``rgb``; ``normal`` ↔ PLY nx/ny/nz and PCD normal_x/y/z; any other per-point scalar
keeps its name. Multi-column attributes other than rgb/normal are stored as ``name_0 … name_k``.
PLY and NPZ also record the cloud's frame; PCD and NPY do not (the caller states it).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.frames import Frame, parse_frame
from tadreamer.io.atomic import atomic_path
from tadreamer.types import PointCloud

__all__ = ["CLOUD_SUFFIXES", "NonFiniteCloudError", "read_cloud", "write_cloud"]

NonFinitePolicy = Literal["error", "drop"]
_FRAME_TAG = "tadreamer_frame"


class NonFiniteCloudError(InputFileError):
    """A cloud has points with NaN/inf coordinates and the policy is ``"error"``; ``count`` of
    ``total`` points are affected (the CLI names its ``--drop-nonfinite`` flag)."""

    def __init__(self, path: str | Path, count: int, total: int) -> None:
        super().__init__(path, f"{count} of {total} points have NaN/inf coordinates (drop them to continue)")
        self.count = count
        self.total = total


def read_cloud(
    path: str | Path,
    frame: Frame | str | None = None,
    nonfinite: NonFinitePolicy = "error",
    on_drop: Callable[[int, int], None] | None = None,
) -> PointCloud:
    """Read a point cloud file.

    ``frame`` overrides the frame stored in the file (default: stored, else ``start``).
    ``nonfinite="drop"`` discards points with NaN/inf coordinates (organized sensor clouds use
    them as placeholders) and calls ``on_drop(dropped, total)`` when there were any; with
    ``"error"`` such points are a :class:`NonFiniteCloudError` that says how many.
    Raises :class:`InputFileError` naming the file for missing, malformed, truncated or empty files.
    """
    p = Path(path)
    reader = _READERS.get(p.suffix.lower())
    if reader is None:
        raise InputFileError(
            p, f"unsupported point-cloud format {p.suffix!r}; use one of {', '.join(CLOUD_SUFFIXES)}"
        )
    if not p.exists():
        raise InputFileError(p, "file not found")
    if p.is_dir():
        raise InputFileError(p, "is a directory, expected a point-cloud file")
    xyz, attrs, stored_frame = reader(p)
    if len(xyz) == 0:
        raise InputFileError(p, "the point cloud contains no points")
    finite = np.isfinite(xyz).all(axis=1)
    if not finite.all():
        bad = int((~finite).sum())
        if nonfinite == "error":
            raise NonFiniteCloudError(p, bad, len(xyz))
        if on_drop is not None:
            on_drop(bad, len(xyz))
        xyz = xyz[finite]
        attrs = {k: v[finite] for k, v in attrs.items()}
        if len(xyz) == 0:
            raise InputFileError(p, "every point has NaN/inf coordinates")
    for name, value in list(attrs.items()):
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            attrs[name] = np.nan_to_num(value, nan=0.0, posinf=0.0, neginf=0.0)
    chosen = parse_frame(frame) if frame is not None else (stored_frame or Frame.START)
    try:
        return PointCloud(xyz, attrs, chosen)
    except ValidationError as exc:
        raise InputFileError(p, str(exc)) from None


def write_cloud(
    path: str | Path,
    cloud: PointCloud,
    *,
    binary: bool = True,
    compressed: bool = True,
) -> Path:
    """Write ``cloud`` atomically; format by suffix.

    PLY: binary little-endian unless ``binary=False``. PCD: ``binary_compressed`` by default,
    ``binary`` with ``compressed=False``, ``ascii`` with ``binary=False``.
    """
    p = Path(path)
    writer = _WRITERS.get(p.suffix.lower())
    if writer is None:
        raise InputFileError(
            p, f"unsupported point-cloud format {p.suffix!r}; use one of {', '.join(CLOUD_SUFFIXES)}"
        )
    with atomic_path(p) as tmp:
        writer(tmp, cloud, binary, compressed)
    return p


# --------------------------------------------------------------------------- helpers

Columns = dict[str, np.ndarray]


def _split_attributes(cloud: PointCloud) -> Columns:
    """Flatten attributes to named scalar columns for formats with scalar fields."""
    cols: Columns = {}
    for name, value in cloud.attributes.items():
        arr = np.asarray(value)
        if name == "rgb" and arr.ndim == 2 and arr.shape[1] == 3:
            cols["rgb"] = arr.astype(np.uint8)
        elif name == "normal" and arr.ndim == 2 and arr.shape[1] == 3:
            for i, axis in enumerate("xyz"):
                cols[f"normal_{axis}"] = arr[:, i]
        elif arr.ndim == 1:
            cols[name] = arr
        else:
            flat = arr.reshape(len(arr), -1)
            for i in range(flat.shape[1]):
                cols[f"{name}_{i}"] = flat[:, i]
    return cols


def _merge_normals(attrs: Columns, names: tuple[str, str, str]) -> None:
    if all(n in attrs for n in names):
        attrs["normal"] = np.stack([attrs.pop(n).astype(np.float64) for n in names], axis=1)


# --------------------------------------------------------------------------- PLY


def _read_ply(p: Path) -> tuple[np.ndarray, Columns, Frame | None]:
    from plyfile import PlyData

    try:
        ply = PlyData.read(str(p))
    except Exception as exc:  # plyfile raises many types for malformed/truncated files
        raise InputFileError(p, f"not a readable PLY file ({_short(exc)})") from None
    if "vertex" not in ply:
        raise InputFileError(p, "PLY file has no 'vertex' element")
    v = ply["vertex"].data
    names = v.dtype.names or ()
    missing = [a for a in "xyz" if a not in names]
    if missing:
        raise InputFileError(p, f"PLY vertex element lacks the properties {missing} (has {list(names)})")
    xyz = np.stack([np.asarray(v[a], dtype=np.float64) for a in "xyz"], axis=1)
    attrs: Columns = {}
    color = next((c for c in (("red", "green", "blue"), ("r", "g", "b")) if all(n in names for n in c)), None)
    for name in names:
        if name in "xyz" or (color and name in color) or v.dtype[name].kind == "O":
            continue
        attrs[name] = np.asarray(v[name])
    if color:
        rgb = np.stack([np.asarray(v[c]) for c in color], axis=1)
        if rgb.dtype.kind == "f":  # some writers store colour as floats in [0, 1]
            rgb = np.clip(np.round(rgb * (255.0 if rgb.max() <= 1.0 else 1.0)), 0, 255)
        attrs["rgb"] = rgb.astype(np.uint8)
    _merge_normals(attrs, ("nx", "ny", "nz"))
    frame = None
    for comment in ply.comments:
        key, _, value = comment.partition("=")
        if key.strip() == _FRAME_TAG:
            try:
                frame = parse_frame(value.strip())
            except ValidationError:
                frame = None
    return xyz, attrs, frame


def _write_ply(tmp: Path, cloud: PointCloud, binary: bool, _compressed: bool) -> None:
    from plyfile import PlyData, PlyElement

    cols = _split_attributes(cloud)
    fields: list[tuple[str, str]] = [("x", "f8"), ("y", "f8"), ("z", "f8")]
    data: dict[str, np.ndarray] = {a: cloud.points[:, i] for i, a in enumerate("xyz")}
    for name, arr in cols.items():
        if name == "rgb":
            for i, c in enumerate(("red", "green", "blue")):
                fields.append((c, "u1"))
                data[c] = arr[:, i]
            continue
        ply_name = {"normal_x": "nx", "normal_y": "ny", "normal_z": "nz"}.get(name, name)
        fields.append((ply_name, _ply_dtype(arr.dtype)))
        data[ply_name] = arr
    rec = np.empty(len(cloud), dtype=fields)
    for name, _ in fields:
        rec[name] = data[name]
    element = PlyElement.describe(rec, "vertex")
    PlyData([element], text=not binary, byte_order="<", comments=[f"{_FRAME_TAG}={cloud.frame.value}"]).write(
        str(tmp)
    )


def _ply_dtype(dtype: np.dtype) -> str:
    kind, size = dtype.kind, dtype.itemsize
    if kind == "b":
        return "u1"
    if kind in "ui" and size <= 4:
        return f"{kind}{size}"
    if kind in "ui":  # PLY has no 64-bit integers
        return "f8"
    return "f4" if size <= 4 else "f8"


# --------------------------------------------------------------------------- PCD


def _read_pcd(p: Path) -> tuple[np.ndarray, Columns, Frame | None]:
    from pypcd4 import PointCloud as PcdCloud

    try:
        pcd = PcdCloud.from_path(p)
        data = pcd.pc_data
        expected = int(pcd.metadata.points)
    except Exception as exc:  # pypcd4 raises many types for malformed/truncated files
        raise InputFileError(p, f"not a readable PCD file ({_short(exc)})") from None
    if len(data) != expected:
        raise InputFileError(
            p, f"PCD header declares {expected} points but the data holds {len(data)} (truncated?)"
        )
    names = data.dtype.names or ()
    missing = [a for a in "xyz" if a not in names]
    if missing:
        raise InputFileError(p, f"PCD file lacks the fields {missing} (has {list(names)})")
    xyz = np.stack([np.asarray(data[a], dtype=np.float64) for a in "xyz"], axis=1)
    attrs: Columns = {}
    for name in names:
        if name in "xyz" or name.startswith("_"):
            continue
        col = np.asarray(data[name])
        if name in ("rgb", "rgba"):
            packed = (
                col.astype(np.float32) if col.dtype.kind == "f" else col.astype(np.uint32).view(np.float32)
            )
            attrs["rgb"] = PcdCloud.decode_rgb(packed).astype(np.uint8)
        else:
            attrs[name] = col
    _merge_normals(attrs, ("normal_x", "normal_y", "normal_z"))
    return xyz, attrs, None


def _write_pcd(tmp: Path, cloud: PointCloud, binary: bool, compressed: bool) -> None:
    from pypcd4 import Encoding
    from pypcd4 import PointCloud as PcdCloud

    cols = _split_attributes(cloud)
    arrays: list[np.ndarray] = [cloud.points[:, 0], cloud.points[:, 1], cloud.points[:, 2]]
    names: list[str] = ["x", "y", "z"]
    types: list[type] = [np.float64, np.float64, np.float64]
    for name, arr in cols.items():
        if name == "rgb":  # packed 0x00RRGGBB as U4: exact in ascii too, and PCL reads it
            c = arr.astype(np.uint32)
            arrays.append((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2])
            types.append(np.uint32)
        else:
            dtype = np.dtype(np.uint8) if arr.dtype.kind == "b" else arr.dtype
            arrays.append(arr.astype(dtype))
            types.append(dtype.type)
        names.append(name)
    pcd = PcdCloud.from_points(arrays, names, types)
    encoding = (Encoding.BINARY_COMPRESSED if compressed else Encoding.BINARY) if binary else Encoding.ASCII
    pcd.save(tmp, encoding=encoding)


# --------------------------------------------------------------------------- NPY / NPZ


def _read_npy(p: Path) -> tuple[np.ndarray, Columns, Frame | None]:
    try:
        arr = np.load(p, allow_pickle=False)
    except Exception as exc:
        raise InputFileError(p, f"not a readable .npy file ({_short(exc)})") from None
    if arr.dtype.names:
        names = arr.dtype.names
        if not all(a in names for a in "xyz"):
            raise InputFileError(p, f"structured .npy lacks x, y, z fields (has {list(names)})")
        xyz = np.stack([arr[a].astype(np.float64) for a in "xyz"], axis=1)
        attrs = {n: np.asarray(arr[n]) for n in names if n not in "xyz"}
        return xyz, attrs, None
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputFileError(p, f".npy array must have shape (N, 3+), but got {arr.shape}")
    if arr.dtype.kind not in "fiu":
        raise InputFileError(p, f".npy array has non-numeric dtype {arr.dtype}")
    attrs = {f"column_{i}": arr[:, i] for i in range(3, arr.shape[1])}
    return arr[:, :3].astype(np.float64), attrs, None


def _write_npy(tmp: Path, cloud: PointCloud, _binary: bool, _compressed: bool) -> None:
    if cloud.attributes:
        raise ValidationError(".npy stores coordinates only; use .npz to keep attributes")
    with open(tmp, "wb") as fh:
        np.save(fh, cloud.points)


def _read_npz(p: Path) -> tuple[np.ndarray, Columns, Frame | None]:
    try:
        with np.load(p, allow_pickle=False) as z:
            content = {k: z[k] for k in z.files}
    except Exception as exc:
        raise InputFileError(p, f"not a readable .npz file ({_short(exc)})") from None
    if "points" not in content:
        raise InputFileError(p, f".npz must contain an array named 'points' (has {sorted(content)})")
    xyz = content.pop("points")
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InputFileError(p, f"'points' must have shape (N, 3), but got {xyz.shape}")
    frame = None
    if "frame" in content:
        try:
            frame = parse_frame(str(content.pop("frame")))
        except ValidationError as exc:
            raise InputFileError(p, str(exc)) from None
    for name, value in content.items():
        if value.ndim == 0 or value.shape[0] != len(xyz):
            raise InputFileError(p, f"array {name!r} has shape {value.shape}, expected {len(xyz)} rows")
    return xyz.astype(np.float64), content, frame


def _write_npz(tmp: Path, cloud: PointCloud, _binary: bool, compressed: bool) -> None:
    arrays = {"points": cloud.points, "frame": np.array(cloud.frame.value), **dict(cloud.attributes)}
    with open(tmp, "wb") as fh:
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text[:200]


Reader = Callable[[Path], tuple[np.ndarray, Columns, "Frame | None"]]
Writer = Callable[[Path, PointCloud, bool, bool], None]
_READERS: dict[str, Reader] = {".ply": _read_ply, ".pcd": _read_pcd, ".npy": _read_npy, ".npz": _read_npz}
_WRITERS: dict[str, Writer] = {".ply": _write_ply, ".pcd": _write_pcd, ".npy": _write_npy, ".npz": _write_npz}
CLOUD_SUFFIXES: tuple[str, ...] = tuple(_READERS)
