"""The backend registry: one table every entry point uses; what is simulated is a field of it,
never a name compared elsewhere; options records match their backends' constructors."""

from __future__ import annotations

import dataclasses
import inspect
import re
from pathlib import Path

import pytest

from tadreamer.backends import BACKENDS, backend_class
from tadreamer.backends.registry import REGISTRY, NoOptions, choose, is_simulated
from tadreamer.errors import ConfigError

SRC = Path(__file__).resolve().parents[2] / "src" / "tadreamer"
#: A comparison of a backend's name with "sim" (the registry's ``simulated`` field decides that).
SIM_TEST = re.compile(r"""[=!]= ?["']sim["']|["']sim["'] in [({]|in \(["']sim["']""")
#: Known places outside the registry, each owned by another issue's files (see the note there):
#: the report labels simulated backends from run.json; the imagine loop's result says whether it
#: was simulated. Remove an entry when its module asks the registry (or its record) instead.
NOT_YET = {"report/html.py", "imagine/loop.py"}
#: Not a backend name: the "source" label of the sim sidecar, the extracted bag, the verdict, and a
#: mission's summary (its report, the closed demo's folder check, a replayed bag's provenance).
LABELS = {
    "sim/sidecar.py",
    "cli/extract.py",
    "experiments/verdict.py",
    "report/mission.py",
    "cli/demo_closed.py",
    "cli/replay.py",
}


def test_no_module_but_the_registry_compares_a_backend_name_with_sim():
    found = sorted(
        str(p.relative_to(SRC))
        for p in SRC.rglob("*.py")
        if SIM_TEST.search(p.read_text(encoding="utf-8")) and p.name != "registry.py"
    )
    assert set(found) <= NOT_YET | LABELS, found


def test_the_lazy_table_is_the_registry():
    assert {k: set(v) for k, v in BACKENDS.items()} == {k: set(v) for k, v in REGISTRY.items()}
    assert [n for n, s in REGISTRY["video"].items() if s.simulated] == ["sim"]
    assert is_simulated("recon", "sim") and not is_simulated("recon", "da3") and not is_simulated("vlm", "x")
    with pytest.raises(ConfigError, match="unknown video backend 'cinema'; choose one of: dashscope"):
        backend_class("video", "cinema")


@pytest.mark.parametrize(
    "spec", [s for t in REGISTRY.values() for s in t.values() if s.kind != "recon"], ids=lambda s: s.name
)
def test_every_option_is_a_constructor_keyword(spec):
    """What ``build_vlm``/``build_video`` pass: each option's name is a keyword of the class."""
    if spec.options is NoOptions or spec.simulated:
        return
    params = inspect.signature(spec.load()).parameters
    for f in dataclasses.fields(spec.options):
        assert f.name in params, (spec.name, f.name)
        assert getattr(spec.options(), f.name) == params[f.name].default, (spec.name, f.name)


def test_a_sim_table_without_the_sim_video_is_refused():
    with pytest.raises(ConfigError, match=r"imagine.sim.width: applies only to the sim backends"):
        choose({}, {"backend": "dashscope"}, {"width": 64}, env={"OPENAI_API_KEY": "k"})


def test_the_sim_vlm_is_implied_only_without_a_key():
    sim = {"scenario": "kfc"}
    assert choose({}, {"backend": "sim"}, sim, "sim", env={}).implied_sim_vlm
    chosen = choose({}, {"backend": "sim"}, sim, "sim", env={"OPENAI_API_KEY": "k"})
    assert (chosen.vlm, chosen.implied_sim_vlm, chosen.simulated) == ("openai", False, True)
