"""Peak RSS and open file descriptors over a long batch (issue 23: bounded over long batches).

Runs ``tadreamer batch`` in process (``--workers 1``) over N tiny simulated runs (scenario
notice, sim backends, 48×36 camera, one candidate) as a child process and samples its resident
set size and open descriptors from /proc (Linux) every 0.2 s, attributing each sample to the runs
finished so far. Prints the figures per tenth of the batch; a leak shows as growth from the first
tenth to the last.

    python benchmarks/bench_batch_resources.py [--runs 50] [--out DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SPEC = """[defaults]
overrides = {{ "imagine.candidates" = 1, "report.html" = false }}
sim = {{ width = 48, height = 36, fps = 4, tof_width = 64, tof_height = 48, frames = 2 }}

[[runs]]
name = "notice"
scenario = "notice"
seeds = {seeds}
"""


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def _finished(out: Path) -> int:
    runs = out / "runs"
    if not runs.is_dir():
        return 0
    done = 0
    for run in runs.iterdir():
        with contextlib.suppress(OSError, ValueError):
            done += json.loads((run / "run.json").read_text()).get("status") in ("ok", "failed")
    return done


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    work = args.out or Path(tempfile.mkdtemp(prefix="bench-batch-"))
    work.mkdir(parents=True, exist_ok=True)
    spec = work / "spec.toml"
    spec.write_text(SPEC.format(seeds=list(range(args.runs))))
    out = work / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    cmd = [sys.executable, "-m", "tadreamer", "batch", str(spec), "--out", str(out), "--workers", "1"]
    t0 = time.monotonic()
    child = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    samples: list[tuple[float, int, float, int]] = []  # (s, runs finished, RSS MB, fds)
    while child.poll() is None:
        try:
            samples.append((time.monotonic() - t0, _finished(out), _rss_mb(child.pid), _fds(child.pid)))
        except (FileNotFoundError, ProcessLookupError):
            break
        time.sleep(0.2)
    err = child.stderr.read() if child.stderr else ""
    failed_runs = "did not finish ok" in err  # runs the pipeline refused (grounding): still measured
    if child.returncode != 0 and not (child.returncode == 1 and failed_runs):
        last = err.strip().splitlines()[-1:]
        print(f"ERROR: the batch exited with {child.returncode}: {last}", file=sys.stderr)
        return 1
    if failed_runs:
        print(err.strip().splitlines()[-1])
    tenth = max(1, args.runs // 10)
    rows = []
    for k in range(0, args.runs, tenth):
        part = [s for s in samples if k <= s[1] < k + tenth]
        if part:
            label = f"{k + 1}-{min(k + tenth, args.runs)}"
            rows.append({"runs": label, "peak_rss_mb": max(s[2] for s in part),
                         "max_fds": max(s[3] for s in part), "samples": len(part)})  # fmt: skip
    result = {"runs": args.runs, "seconds": round(time.monotonic() - t0, 1), "by_tenth": rows,
              "peak_rss_mb": max(s[2] for s in samples), "max_fds": max(s[3] for s in samples)}  # fmt: skip
    print(f"{args.runs} runs in {result['seconds']} s; peak RSS {result['peak_rss_mb']:.0f} MB, "
          f"at most {result['max_fds']} open fds")  # fmt: skip
    for r in rows:
        print(f"  runs {r['runs']:>7s}: peak RSS {r['peak_rss_mb']:7.1f} MB, open fds ≤ {r['max_fds']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
