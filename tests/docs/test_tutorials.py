"""The tutorials run as written: docs/tutorial.md, then docs/tutorial-stages.md, in order, in one
folder, and what they show as output is what the commands print.

Conventions in the two files (read here, invisible when rendered):

- every ```bash block is run with bash (``set -e``), in one scratch folder that has the
  repository's ``examples/``; ``tadreamer`` and ``python`` are this interpreter, and ``make demo``
  is what that target runs (``tadreamer demo``: the set-up part is the Makefile's, not the docs');
- a block after ``<!-- doc-test: skip … -->`` is not run (it needs keys, a robot or a GPU);
- a ```text block after ``<!-- doc-test: output -->`` shows output of the bash block before it:
  each of its lines must appear in that output, in order (spaces collapsed; in table rows
  ``│ … │`` the numbers are not compared, they are timings; a line ending in ``…`` is a prefix of
  the printed one; the scratch folder's path is left out).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS = (ROOT / "docs" / "tutorial.md", ROOT / "docs" / "tutorial-stages.md")
_FENCE = re.compile(r"^```(\w*)\s*$")


@dataclass
class Block:
    """A fenced block: its language, text, line in its file, and the marker before it."""

    lang: str
    text: str
    line: int
    marker: str = ""


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of a markdown file, each with the ``doc-test`` marker just before it."""
    out: list[Block] = []
    lines = path.read_text(encoding="utf-8").splitlines()
    marker, i = "", 0
    while i < len(lines):
        line = lines[i]
        if line.strip().startswith("<!-- doc-test:"):
            marker = line.strip()[len("<!-- doc-test:") : -len("-->")].strip()
        fence = _FENCE.match(line)
        if fence:
            start, i = i, i + 1
            body = []
            while i < len(lines) and not lines[i].startswith("```"):
                body.append(lines[i])
                i += 1
            out.append(Block(fence.group(1), "\n".join(body) + "\n", start + 1, marker))
            marker = ""
        elif line.strip() and not line.strip().startswith("<!--"):
            marker = ""
        i += 1
    return out


def _norm(line: str, folder: Path) -> str:
    line = line.replace(f"{folder}/", "").replace(str(folder), ".")
    if line.lstrip().startswith("│"):
        line = re.sub(r"\d+(\.\d+)?", "#", line)
    return " ".join(line.split())


def shown_in(expected: str, actual: str, folder: Path) -> list[str]:
    """The lines of ``expected`` that do not appear in ``actual`` in order (empty: all shown)."""
    got = [_norm(x, folder) for x in actual.splitlines()]
    missing, k = [], 0
    for want in (_norm(x, folder) for x in expected.splitlines()):
        if not want:
            continue
        prefix = want[:-1].rstrip() if want.endswith("…") else None  # "…": the rest varies (timings)
        j = next(
            (j for j in range(k, len(got)) if (got[j].startswith(prefix) if prefix else got[j] == want)), None
        )
        if j is None:
            missing.append(want)
        else:
            k = j + 1
    return missing


def _shims(folder: Path) -> dict[str, str]:
    bin_dir = folder / ".bin"
    bin_dir.mkdir()
    shims = {
        "tadreamer": f'exec "{sys.executable}" -m tadreamer "$@"',
        "python": f'exec "{sys.executable}" "$@"',
        "make": 'if [ "$*" = demo ]; then exec tadreamer demo; fi\n'
        'echo "make $*: not in the doc test" >&2; exit 2',
    }
    for name, body in shims.items():
        path = bin_dir / name
        path.write_text(f"#!/bin/sh\n{body}\n")
        path.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OPENAI", "DASHSCOPE"))}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = str(ROOT / "src")
    env["COLUMNS"] = "200"
    env["PAGER"] = "cat"
    return env


def test_both_tutorials_run_as_written_and_print_what_they_show(tmp_path):
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    env = _shims(tmp_path)
    failures: list[str] = []
    last_output = ""
    for doc in TUTORIALS:
        for block in blocks(doc):
            where = f"{doc.name}:{block.line}"
            if block.lang == "bash" and not block.marker.startswith("skip"):
                run = subprocess.run(
                    ["bash", "-e", "-c", block.text], cwd=tmp_path, env=env, capture_output=True, text=True,
                    timeout=600,
                )  # fmt: skip
                last_output = run.stdout + run.stderr
                if os.environ.get("TADREAMER_DOCTEST_DUMP"):  # to write the docs' output blocks from
                    with open(os.environ["TADREAMER_DOCTEST_DUMP"], "a", encoding="utf-8") as dump:
                        dump.write(f"=== {where}\n{block.text}--- output\n{last_output}\n")
                tail = last_output[-3000:]
                assert run.returncode == 0, f"{where}: exit {run.returncode}\n{block.text}\n{tail}"
            elif block.lang == "text" and block.marker.startswith("output"):
                missing = shown_in(block.text, last_output, tmp_path)
                if missing:
                    failures.append(f"{where}: not printed: {missing}\n--- printed:\n{last_output[-4000:]}")
    assert not failures, "\n\n".join(failures)


def test_the_conventions_are_read_as_documented(tmp_path):
    md = tmp_path / "t.md"
    md.write_text(
        "<!-- doc-test: skip needs keys -->\n```bash\nexit 1\n```\n\n```bash\necho a\n```\n"
        "<!-- doc-test: output -->\n```text\n│ plan │ ok │ 0.3 │\n```\n"
    )
    found = blocks(md)
    kinds = [(b.lang, b.marker) for b in found]
    assert kinds == [("bash", "skip needs keys"), ("bash", ""), ("text", "output")]
    assert shown_in("│ plan │ ok │ 0.3 │", "│ plan   │ ok  │ 12.5 │", tmp_path) == []
    assert shown_in("b\na", "a\nb", tmp_path) == ["a"]  # order counts
    assert shown_in(f"x {tmp_path}/run", "x run", tmp_path) == []
    assert shown_in("rmse 0.02 m, …", "rmse 0.02 m, 5.47 s", tmp_path) == []
    assert shown_in("rmse 0.02 m, …", "rmse 0.03 m, 5.47 s", tmp_path) == ["rmse 0.02 m, …"]
