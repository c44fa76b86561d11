"""The run's ``observation/`` folder, from any of the three sources a run accepts.

- an observation folder (``tadreamer extract``, ``tadreamer sim render``): checked with the one
  reader (:func:`tadreamer.io.observation.read_observation`) and copied;
- a ROS bag: extracted with :func:`tadreamer.io.extract.extract` (extrinsics from ``/tf_static``
  or the ``extrinsics`` file, ``T_world_start`` from the odometry);
- a folder of images plus a measured cloud: written with the one writer
  (:class:`~tadreamer.io.observation.ObservationWriter`). A cloud tagged ``start`` needs no
  extrinsics; any other is the sensor's, mapped by the ``extrinsics`` file (else the identity,
  said loudly). ``T_world_start`` comes from the ``world`` transform file, else the identity.

The user's files are only read. The folder appears in the run only once complete (staged).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from tadreamer.errors import ConfigError, InputFileError
from tadreamer.frames import Frame
from tadreamer.io.atomic import read_json, staged_directory
from tadreamer.io.images import IMAGE_SUFFIXES, image_files, read_rgb
from tadreamer.io.observation import T_CAM_START, Observation, ObservationWriter, read_observation
from tadreamer.pipeline.config import ObservationSettings
from tadreamer.types import Intrinsics

__all__ = ["build_observation"]


def build_observation(settings: ObservationSettings, out: Path) -> Observation:
    """Write the observation the settings name into folder ``out`` (replaced); returns it as read."""
    if settings.kind == "folder":
        return _copy_folder(settings.source, out)
    if settings.kind == "bag":
        return _extract_bag(settings, out)
    return _from_files(settings, out)


def _copy_folder(source: Path, out: Path) -> Observation:
    read_observation(source)  # every problem named by its file before anything is copied
    with staged_directory(out) as tmp:
        shutil.copytree(source, tmp, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".*"))
        read_observation(tmp)
    return read_observation(out)


def _extract_bag(settings: ObservationSettings, out: Path) -> Observation:
    from tadreamer.io.extract import ExtractOptions, extract

    try:
        options = ExtractOptions(extrinsics_file=settings.extrinsics, force=True, **dict(settings.extract))
    except TypeError as exc:
        raise ConfigError(f"[observation.extract]: {exc}") from None
    extract(settings.source, out, options)
    return read_observation(out)


def _from_files(settings: ObservationSettings, out: Path) -> Observation:
    from tadreamer.io.clouds import read_cloud
    from tadreamer.io.extract import read_extrinsics_file
    from tadreamer.io.transforms import TransformGraph, read_transform_file

    folder = settings.source
    if not folder.is_dir():
        raise InputFileError(folder, "frames folder not found" if not folder.exists() else "not a folder")
    images = image_files(folder)
    if not images:
        raise InputFileError(folder, f"contains no image frames ({', '.join(IMAGE_SUFFIXES)})")
    assert settings.measured is not None  # validated
    cloud = read_cloud(settings.measured, nonfinite="drop")
    if cloud.frame is Frame.WORLD:
        raise InputFileError(
            settings.measured,
            "is tagged 'world'; give the cloud as recorded (its sensor frame) or in 'start'",
        )
    stamps = _stamps(folder, images, settings.frame_interval_s)
    with ObservationWriter(out, source="files", force=True, inputs=[("frames", folder)]) as obs:
        obs.describe_frames(kind="color", frame_id="camera", encoding="rgb8", images_from=str(folder))
        for path, stamp in zip(images, stamps, strict=True):
            obs.add_frame(read_rgb(path), stamp)
        intrinsics = _intrinsics(settings, images[0])
        if intrinsics is not None:
            obs.set_camera(intrinsics, frame_id="camera")
        sensor = cloud.with_points(cloud.points, Frame.SENSOR)
        obs.set_measured(sensor, frame_id=cloud.frame.value, stamp_ns=stamps[0], file=str(settings.measured))
        if cloud.frame is Frame.START:
            obs.set_extrinsics(T_CAM_START, "none-needed", f"{settings.measured.name} is in 'start' already")
        elif settings.extrinsics is not None:
            obs.set_extrinsics(read_extrinsics_file(settings.extrinsics), "file", str(settings.extrinsics))
        if settings.world is not None:
            graph = TransformGraph()
            for transform in read_transform_file(settings.world):
                graph.add(transform)
            if not graph.connected("world", "start"):
                raise InputFileError(settings.world, "holds no T_world_start")
            obs.set_world(graph.lookup("world", "start"), "given", detail=str(settings.world))
    return obs.observation


def _stamps(folder: Path, images: list[Path], interval_s: float) -> list[int]:
    """Stamps (ns) from a frames.json beside or inside the folder, else ``interval_s`` apart."""
    for candidate in (folder / "frames.json", folder.parent / "frames.json"):
        if candidate.is_file():
            data = read_json(candidate)
            entries = data.get("frames", []) if isinstance(data, dict) else []
            by_name = {
                Path(str(e["file"])).name: e
                for e in entries
                if isinstance(e, dict) and "file" in e and ("stamp_ns" in e or "t" in e)
            }
            if all(p.name in by_name for p in images):
                out = []
                for p in images:
                    e = by_name[p.name]
                    out.append(int(e["stamp_ns"]) if "stamp_ns" in e else round(float(e["t"]) * 1e9))
                return out
    return [round(i * interval_s * 1e9) for i in range(len(images))]


def _intrinsics(settings: ObservationSettings, first: Path) -> Intrinsics | None:
    import math

    from PIL import Image

    if settings.camera is not None:
        try:
            return Intrinsics.from_dict(read_json(settings.camera))
        except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise InputFileError(settings.camera, f"not a camera.json ({exc})") from None
    if settings.hfov_deg is not None:
        with Image.open(first) as img:
            width, height = img.size
        return Intrinsics.from_fov(math.radians(settings.hfov_deg), width, height)
    return None
