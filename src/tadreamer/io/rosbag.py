"""ROS bags without a ROS install, through rosbags' AnyReader.

Accepted inputs: a ROS 1 ``.bag`` file; a ROS 2 bag as its directory, its ``metadata.yaml``,
or one of its ``.db3`` (sqlite3) or ``.mcap`` storage files. Every failure of the underlying
reader (truncated file, bad index, undecodable message) becomes an :class:`InputFileError`
naming the bag, and a topic that is not there is an error listing the topics that are.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from tadreamer.errors import InputFileError

__all__ = ["BAG_SUFFIXES", "Bag", "BagMessage", "TopicSummary", "open_bag", "resolve_bag_path"]

#: What a user may point at, and which ROS generation it is.
BAG_SUFFIXES: dict[str, str] = {".bag": "ros1", ".db3": "ros2", ".mcap": "ros2"}


@dataclass(frozen=True)
class TopicSummary:
    """A topic in a bag: its name, ROS message type (``pkg/msg/Name``) and message count."""

    name: str
    msgtype: str
    count: int

    def describe(self) -> str:
        return f"{self.name} ({self.msgtype}, {self.count} msgs)"


@dataclass(frozen=True)
class BagMessage:
    """One deserialised message; ``log_time_ns`` is when the recorder received it."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


def resolve_bag_path(path: str | Path) -> tuple[Path, str]:
    """(path to open, "ros1" | "ros2") for what the user gave, or InputFileError saying why not."""
    p = Path(path)
    if not p.exists():
        raise InputFileError(p, "bag not found")
    if p.is_dir():
        if not (p / "metadata.yaml").is_file():
            raise InputFileError(p, "directory is not a ROS 2 bag (it has no metadata.yaml)")
        return p, "ros2"
    if p.name == "metadata.yaml":
        return p.parent, "ros2"
    kind = BAG_SUFFIXES.get(p.suffix.lower())
    if kind is None:
        raise InputFileError(
            p,
            f"unrecognised bag format {p.suffix!r}; give a ROS 1 .bag file or a ROS 2 bag "
            "(its directory, metadata.yaml, .db3 or .mcap file)",
        )
    if p.stat().st_size == 0:
        raise InputFileError(p, "the bag file is empty")
    return p, kind


def _reader_errors() -> tuple[type[BaseException], ...]:
    """Exceptions the readers raise on a malformed or truncated file."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        SerdeError,
        TypesysError,
        sqlite3.Error,
        struct.error,
        EOFError,
        OSError,
        KeyError,
        IndexError,
        ValueError,
        AssertionError,
    )


class Bag:
    """An open bag (use as a context manager, or :func:`open_bag`)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.source, self.kind = resolve_bag_path(self.path)
        self._reader: Any = None

    # ------------------------------------------------------------------ life cycle

    def __enter__(self) -> Bag:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        # The default typestore only matters for ROS 2 storage files without embedded definitions.
        try:
            reader = AnyReader([self.source], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader.open()
        except _reader_errors() as exc:
            raise InputFileError(self.path, f"not a readable ROS bag ({_reason(exc)})") from None
        self._reader = reader
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            try:
                reader.close()
            except _reader_errors():
                if exc is None:
                    raise

    @property
    def reader(self) -> Any:
        if self._reader is None:
            raise RuntimeError("Bag is not open; use it as a context manager")
        return self._reader

    # ------------------------------------------------------------------ contents

    @property
    def start_ns(self) -> int:
        """Log time (ns) of the earliest message."""
        return int(self.reader.start_time)

    @property
    def end_ns(self) -> int:
        """Log time (ns) just after the latest message."""
        return int(self.reader.end_time)

    @property
    def topics(self) -> dict[str, TopicSummary]:
        """Every topic, sorted by name."""
        out: dict[str, TopicSummary] = {}
        for name, info in sorted(self.reader.topics.items()):
            out[name] = TopicSummary(name, str(info.msgtype or "mixed types"), int(info.msgcount))
        return out

    def describe_topics(self) -> str:
        topics = self.topics
        if not topics:
            return "the bag has no topics"
        return "topics in the bag: " + "; ".join(t.describe() for t in topics.values())

    def require_topic(self, name: str, msgtypes: Collection[str], role: str) -> TopicSummary:
        """The topic ``name`` if it exists with one of ``msgtypes``; otherwise an error that says
        what the bag holds. ``role`` ("image topic", …) words the message."""
        topic = self.topics.get(name)
        if topic is None:
            raise InputFileError(self.path, f"{role} {name!r} is not in the bag; {self.describe_topics()}")
        if topic.msgtype not in msgtypes:
            wanted = " or ".join(sorted(msgtypes))
            raise InputFileError(self.path, f"{role} {name!r} has type {topic.msgtype}, expected {wanted}")
        if topic.count == 0:
            raise InputFileError(self.path, f"{role} {name!r} has no messages")
        return topic

    def topics_of_type(self, msgtypes: Collection[str]) -> list[TopicSummary]:
        return [t for t in self.topics.values() if t.msgtype in msgtypes]

    def messages(
        self,
        topics: Collection[str],
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Deserialised messages on ``topics`` with start_ns ≤ log time < stop_ns, in log-time order."""
        reader = self.reader
        wanted = set(topics)
        connections = [c for c in reader.connections if c.topic in wanted]
        if not connections:
            return
        errors = _reader_errors()
        stream = reader.messages(connections=connections, start=start_ns, stop=stop_ns)
        while True:
            try:
                item = next(stream, None)
                if item is None:
                    return
                connection, log_time, raw = item
                msg = reader.deserialize(raw, connection.msgtype)
            except errors as exc:
                raise InputFileError(self.path, f"the bag is corrupt or truncated ({_reason(exc)})") from None
            yield BagMessage(connection.topic, connection.msgtype, int(log_time), msg)


def open_bag(path: str | Path) -> Bag:
    """``with open_bag(path) as bag:`` — the bag, opened."""
    return Bag(path)


def _reason(exc: BaseException) -> str:
    text = " ".join(str(a) for a in exc.args if a).strip() or type(exc).__name__
    return text.splitlines()[0][:300]
