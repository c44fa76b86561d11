"""Prompt files, config overrides and the length-limited video prompt."""

from __future__ import annotations

import pytest

from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.imagine.config import ImagineConfig, read_config_file
from tadreamer.imagine.prompt_set import PROMPT_NAMES, PromptSet
from tadreamer.imagine.schemas import MAX_FIX_CHARS, NavigationPrompt
from tadreamer.imagine.video_prompt import combine_prompt

GEN = PromptSet.default().gen


def _nav(route="Drive forward 3 m, turn left around the red box and continue to the wall.", **kw):
    return NavigationPrompt(
        route=route, mode=kw.get("mode", "Ground only."), stop=kw.get("stop", "Stop at the wall.")
    )


def test_default_prompts_are_the_package_files():
    prompts = PromptSet.default()
    for name in PROMPT_NAMES:
        assert getattr(prompts, name).strip(), name
        assert prompts.sources[name] == f"package:{name}.txt"
    # P_gen carries the paper's visual constraints; P_eval names the violation classes.
    assert "first-person" in prompts.gen.lower() and "cuts" in prompts.gen and "zoom" in prompts.gen
    for violation in (
        "unexpected object motion",
        "newly introduced actor",
        "zoom-only",
        "off-route",
        "wrong mode",
    ):
        assert violation in prompts.eval


def test_short_parts_are_joined_whole_in_order():
    p = combine_prompt(_nav(), GEN, "No people or moving objects.")
    assert p.text == f"{_nav().text()} {GEN} Corrections: No people or moving objects."
    assert p.shortened == () and len(p.text) <= 800


def test_no_fix_means_no_corrections_part():
    assert "Corrections" not in combine_prompt(_nav(), GEN).text


def test_long_generation_prompt_loses_sentences_first_and_the_fix_is_never_cut():
    gen = " ".join(f"Constraint number {k} keeps the scene as it is." for k in range(40))
    fix = "All objects are stationary and do not move. " * 6
    p = combine_prompt(_nav(), gen, fix)
    assert len(p.text) <= 800
    assert p.text.endswith("Corrections: " + " ".join(fix.split()))
    assert _nav().text() in p.text  # the navigation prompt is whole
    assert p.generation.startswith("Constraint number 0")
    assert p.shortened and all("generation prompt" in s for s in p.shortened)


def test_long_route_is_cut_at_a_word_boundary_keeping_mode_and_stop():
    route = "Drive forward past the bench and the fountain " * 30
    p = combine_prompt(
        _nav(route=route, mode="Take off at the stairs.", stop="Hover at the sign."), GEN, "No people."
    )
    assert len(p.text) <= 800
    assert "Mode: Take off at the stairs. Stop: Hover at the sign." in p.text
    assert p.text.endswith("Corrections: No people.")
    cut_route = p.navigation.split(" Mode:")[0].removeprefix("Route: ")
    assert cut_route.endswith("…") and route.startswith(cut_route[:-1].rstrip())
    assert any("route cut" in s for s in p.shortened)
    assert p.generation  # P_gen's first sentence survives when the route can give way
    assert p.generation == GEN.split(". ")[0] + "."


def test_everything_long_still_fits_and_keeps_the_fix():
    long = "word " * 400
    fix = "x" * MAX_FIX_CHARS
    p = combine_prompt(NavigationPrompt(route=long, mode=long, stop=long), long, fix)
    assert len(p.text) <= 800 and p.text.endswith(fix)


def test_a_fix_too_long_for_the_limit_is_refused():
    with pytest.raises(ValidationError, match="corrective prompt"):
        combine_prompt(_nav(), GEN, "y" * 450)


def test_config_file_sets_the_loop_and_overrides_prompts(tmp_path):
    (tmp_path / "judge.txt").write_text("Judge strictly.\n")
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(
        "[imagine]\ncandidates = 3\nmax_rounds = 2\nduration_s = 4\n"
        '[imagine.prompts]\neval = "judge.txt"\ngen = { text = "One continuous shot." }\n'
        '[imagine.vlm]\nmodel = "qwen-vl-max"\nkey_env = "DASHSCOPE_API_KEY"\n'
    )
    parsed = read_config_file(cfg)
    assert parsed.config == ImagineConfig(candidates=3, max_rounds=2, duration_s=4.0)
    assert parsed.prompts.eval == "Judge strictly." and parsed.prompts.sources["eval"] == str(
        tmp_path / "judge.txt"
    )
    assert parsed.prompts.gen == "One continuous shot." and parsed.prompts.sources["gen"] == "inline"
    assert parsed.prompts.sem == PromptSet.default().sem
    assert parsed.section("vlm") == {"model": "qwen-vl-max", "key_env": "DASHSCOPE_API_KEY"}


@pytest.mark.parametrize(
    ("text", "error", "message"),
    [
        ("[imagine]\ncandidatez = 3\n", ConfigError, "imagine.candidatez: unknown key"),
        ("[imagine]\ncandidates = 'five'\n", ConfigError, "imagine.candidates: must be an integer"),
        ("[imagine]\ncandidates = 0\n", ConfigError, "imagine.candidates: must be >= 1"),
        ('[imagine.vlm]\napi_key = "sk-123"\n', ConfigError, "keys come only from the environment"),
        ('[imagine.prompts]\nsemm = "x.txt"\n', ConfigError, "unknown prompt"),
        ('[imagine.prompts]\nsem = "nowhere.txt"\n', InputFileError, "nowhere.txt: not found"),
        ('[imagine.prompts]\nsem = { text = "  " }\n', ConfigError, "is empty"),
        ("[imagine\n", InputFileError, "invalid TOML"),
    ],
)
def test_config_file_errors_name_the_file_and_key(tmp_path, text, error, message):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(text)
    with pytest.raises(error, match=message) as info:
        read_config_file(cfg)
    assert str(cfg) in str(info.value) or "nowhere.txt" in str(info.value)


def test_missing_config_file(tmp_path):
    with pytest.raises(InputFileError, match="config file not found"):
        read_config_file(tmp_path / "none.toml")


def test_flags_override_only_what_is_given():
    base = ImagineConfig(candidates=3)
    assert base.replace(candidates=None, seed=4) == ImagineConfig(candidates=3, seed=4)
