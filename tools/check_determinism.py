"""Catch CPU- and load-dependent results on a developer's machine (issue 23).

Reruns the determinism-sensitive tests and a fixed workload (``tools/determinism_probe.py``)
under each variant, and compares the workload's figures with the baseline run:

- ``numpy-no-avx512`` / ``numpy-no-avx2``: numpy's SIMD dispatch switched off above AVX2 / above
  SSE4.2 (``NPY_DISABLE_CPU_FEATURES`` with this numpy's own dispatch target names; on AVX-512
  machines this changes the last bits of sin, exp, log…);
- ``openblas-haswell`` / ``openblas-sandybridge``: OpenBLAS's kernels for older CPUs
  (``OPENBLAS_CORETYPE``): another summation order in every matrix product;
- ``loaded``: the baseline with one busy process per CPU running alongside.

Exact figures (sample counts, choices, file hashes) must be identical in every variant; floats
within a relative 1e-6. Exit status 1 names each difference and each failing test. Usage:
``python tools/check_determinism.py [--variants a,b] [--no-tests]`` (``make check-determinism``).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: Tests whose outcome hinges on bit-identical arithmetic or bytes.
TESTS = [
    "tests/planning/test_planning_bounds.py::test_a_utm_map_is_planned_in_its_own_frame_without_losing_precision",
    "tests/planning/test_planning_bounds.py::test_large_coordinates_plan_like_small_ones",
    "tests/io/test_io_video.py::test_the_same_frames_always_encode_to_the_same_bytes",
    "tests/pipeline/test_pipeline_run.py::test_a_changed_instruction_reruns_imagine_and_what_its_outputs_change",
]
REL_TOL = 1e-6
#: Probe workloads that need the shared sample data (``TADREAMER_SHARED_DATA`` or ../shared/data).
SHARED_WORKLOADS = ("plan-utm", "plan-desert")


def _dispatch_targets() -> list[str]:
    try:  # numpy >= 2
        from numpy._core._multiarray_umath import __cpu_dispatch__
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__
    return list(__cpu_dispatch__)


def variants() -> dict[str, dict[str, str]]:
    targets = _dispatch_targets()
    avx512 = [t for t in targets if "AVX512" in t or t == "X86_V4"]
    avx2 = avx512 + [t for t in targets if t in ("X86_V3", "AVX2", "FMA3", "AVX", "F16C")]
    return {
        "baseline": {},
        "numpy-no-avx512": {"NPY_DISABLE_CPU_FEATURES": " ".join(avx512)},
        "numpy-no-avx2": {"NPY_DISABLE_CPU_FEATURES": " ".join(avx2)},
        "openblas-haswell": {"OPENBLAS_CORETYPE": "Haswell"},
        "openblas-sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
        "loaded": {},
    }


def _burn(stop: float) -> None:
    x = 1.0
    while time.monotonic() < stop:
        x = math.sin(x) + 1.0


def _run(cmd: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    full = {**os.environ, "PYTHONPATH": str(ROOT / "src"), **env}
    return subprocess.run(cmd, cwd=ROOT, env=full, capture_output=True, text=True, check=False)


def run_variant(name: str, env: dict[str, str], tests: bool) -> tuple[dict[str, Any], str | None]:
    """The probe's figures and, when the tests fail, their summary."""
    burners: list[multiprocessing.Process] = []
    if name == "loaded":
        stop = time.monotonic() + 1800
        burners = [multiprocessing.Process(target=_burn, args=(stop,)) for _ in range(os.cpu_count() or 2)]
        for b in burners:
            b.start()
    try:
        failure = None
        if tests:
            done = _run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *TESTS], env)
            if done.returncode != 0:
                failure = (done.stdout + done.stderr).strip().splitlines()[-1]
        probe = _run([sys.executable, str(ROOT / "tools" / "determinism_probe.py")], env)
        if probe.returncode != 0:
            raise SystemExit(f"ERROR: the probe failed under {name}: {probe.stderr.strip().splitlines()[-1]}")
        return json.loads(probe.stdout), failure
    finally:
        for b in burners:
            b.terminate()
            b.join()


def differences(base: dict[str, Any], other: dict[str, Any]) -> list[str]:
    """Where ``other`` differs from ``base``: exact figures at all, floats beyond REL_TOL."""
    out = []
    for work, figures in base.items():
        got = other.get(work)
        if got is None:
            out.append(f"{work}: missing")
            continue
        for key, value in figures["exact"].items():
            if got["exact"].get(key) != value:
                out.append(f"{work}.{key}: {value!r} → {got['exact'].get(key)!r}")
        for key, value in figures["approx"].items():
            a, b = _flat(value), _flat(got["approx"].get(key))
            worst = max((abs(x - y) / max(abs(x), 1.0) for x, y in zip(a, b, strict=True)), default=0.0)
            if worst > REL_TOL:
                out.append(f"{work}.{key}: {value} → {got['approx'].get(key)} (relative {worst:.1e})")
    return out


def _flat(v: Any) -> list[float]:
    return [float(x) for x in v] if isinstance(v, list) else [float(v)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", help="comma-separated subset (baseline always runs)")
    parser.add_argument("--no-tests", action="store_true", help="only the probe workload")
    args = parser.parse_args(argv)
    table = variants()
    chosen = [
        "baseline",
        *[v for v in (args.variants or ",".join(table)).split(",") if v and v != "baseline"],
    ]
    unknown = [v for v in chosen if v not in table]
    if unknown:
        print(
            f"ERROR: unknown variant(s) {', '.join(unknown)}; choose from {', '.join(table)}", file=sys.stderr
        )
        return 2
    base, problems = None, []
    for name in chosen:
        t0 = time.monotonic()
        figures, failure = run_variant(name, table[name], not args.no_tests)
        diffs = [] if base is None else differences(base, figures)
        base = base or figures
        status = "ok" if not (diffs or failure) else "DIFFERS"
        print(f"{name:22s} {status:8s} {time.monotonic() - t0:6.1f} s  {table[name] or ''}")
        if name == "baseline":
            for work in SHARED_WORKLOADS:
                if work not in figures:
                    print(f"    {work}: skipped, no shared data (set TADREAMER_SHARED_DATA)")
        for d in diffs:
            print(f"    {d}")
        if failure:
            print(f"    tests: {failure}")
        problems += [f"{name}: {d}" for d in diffs] + ([f"{name}: tests {failure}"] if failure else [])
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
