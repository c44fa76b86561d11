"""`tadreamer extract`: a robot's bag → an observation folder (thin layer over io.extract)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tadreamer.cli.common import console, handle_errors
from tadreamer.io.extract import (
    DEFAULT_CLOUD_TOPIC,
    DEFAULT_IMAGE_TOPICS,
    DEFAULT_MIN_CONFIDENCE,
    DEFAULT_ODOM_TOPIC,
    ExtractOptions,
    ExtractSummary,
    extract,
)

# One line per paragraph: rich re-wraps paragraphs to the terminal but keeps hard line breaks.
_HELP = "\n\n".join(
    [
        "Extract frames, the measured cloud, intrinsics and odometry from a ROS bag.",
        "BAG is a ROS 1 .bag file or a ROS 2 bag (its folder, metadata.yaml, .db3 or .mcap file); "
        "no ROS install is needed. Topic defaults fit the Odin1 module.",
        "OUT gets: frames/NNNNNN.png and frames.json (every image in the window, with stamps); "
        "measured.ply and measured.json (the cloud nearest in time to the first image, in its sensor "
        "frame, with its frame_id and stamp); camera.json (intrinsics, when a CameraInfo topic exists); "
        "odometry.json (when the odometry topic exists); extract.json (topics, window, notes). "
        "OUT appears only when everything succeeded.",
    ]
)


def register(app: typer.Typer) -> None:
    """Add ``extract`` to ``app``."""
    app.command("extract", help=_HELP)(extract_command)


@handle_errors
def extract_command(
    bag: Annotated[
        Path,
        typer.Argument(
            metavar="BAG", help="ROS 1 .bag file, or ROS 2 bag folder / metadata.yaml / .db3 / .mcap."
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder (created; must be empty unless --force).")
    ],
    cloud_topic: Annotated[
        str, typer.Option("--cloud-topic", help="sensor_msgs/PointCloud2 topic.")
    ] = DEFAULT_CLOUD_TOPIC,
    image_topic: Annotated[
        str | None,
        typer.Option(
            "--image-topic",
            help=f"Image or CompressedImage topic. Default: {DEFAULT_IMAGE_TOPICS[0]}, "
            f"falling back to {DEFAULT_IMAGE_TOPICS[1]}.",
        ),
    ] = None,
    odom_topic: Annotated[
        str | None,
        typer.Option(
            "--odom-topic",
            help=f"nav_msgs/Odometry topic. Default: {DEFAULT_ODOM_TOPIC} (skipped with a note when absent).",
        ),
    ] = None,
    camera_info_topic: Annotated[
        str | None,
        typer.Option(
            "--camera-info-topic",
            help="sensor_msgs/CameraInfo topic. Default: the camera_info topic beside the image topic "
            "(/ns/image → /ns/camera_info), else the CameraInfo topic sharing the longest namespace "
            "with it, else the only one in the bag; none found → a note and no camera.json.",
        ),
    ] = None,
    start: Annotated[
        float, typer.Option("--start", help="Window start in seconds after the bag's first message.")
    ] = 0.0,
    duration: Annotated[
        float | None,
        typer.Option("--duration", help="Window length in seconds. Default: to the end of the bag."),
    ] = None,
    min_confidence: Annotated[
        float | None,
        typer.Option(
            "--min-confidence",
            help=f"Drop cloud points whose confidence is below this. Default: {DEFAULT_MIN_CONFIDENCE:g} "
            "when the cloud has a confidence field.",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace OUT if it exists and is not empty.")
    ] = False,
) -> None:
    options = ExtractOptions(
        cloud_topic=cloud_topic,
        image_topic=image_topic,
        odom_topic=odom_topic,
        camera_info_topic=camera_info_topic,
        start_s=start,
        duration_s=duration,
        min_confidence=min_confidence,
        force=force,
    )
    _print(extract(bag, out, options))


def _print(summary: ExtractSummary) -> None:
    w, h = summary.image_size
    lines = [
        f"wrote {summary.out}",
        f"  frames      {summary.frame_count} × {w}×{h} {summary.image_kind} from {summary.image_topic}",
        f"  measured    {summary.cloud_points} points from {summary.cloud_topic} (frame_id "
        f"{summary.cloud_frame_id!r}, {summary.cloud_offset_s:+.3f} s from the first image)",
    ]
    if summary.camera_info_topic:
        lines.append(f"  camera      intrinsics from {summary.camera_info_topic}")
    if summary.odom_topic and summary.odom_count:
        lines.append(f"  odometry    {summary.odom_count} poses from {summary.odom_topic}")
    lines += [f"  note: {note}" for note in summary.notes]
    for line in lines:
        console.print(line, highlight=False, markup=False, soft_wrap=True)
