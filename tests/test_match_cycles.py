"""``make match-cycles``' report (bench/match_cycles.py, bench/fire_engine.py) from rows made here.

The comparison itself renders with Cycles for about twenty minutes, so it is a benchmark, not a test; what
is tested is how its numbers become the table: the targets judged only where the reference is quiet
enough, a bound where Cycles never reaches Volray's error, the model's own error with the reference's
noise taken out, and the committed report matching its JSON.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import fire_engine, match_cycles

ROOT = Path(__file__).resolve().parents[1]
HOST = {"cpu": "Test CPU", "cores": 2, "date": "2026-12-22T00:00:00+00:00"}


def row(scene: str, rmse: float, luminance: float, noise: float, needed=None, **extra) -> dict:
    return {"scene": scene, "size": [96, 72], "cycles_samples": 1024, "cycles_seeds": 4, "cycles_s": [10.0, 10.0],
            "volray_s": 0.05, "volray_first_s": 0.5, "volray_engine_s": 0.02, "speedup": 200.0,
            "volray_error": {"rmse": 0.001, "relative_rmse": rmse, "luminance_error": luminance},
            "cycles_noise": {"one_seed": 2 * noise, "reference": noise}, "cycles_ladder": [],
            "cycles_to_volray_error": needed, "speedup_at_volray_error": 150.0,
            "speedup_at_volray_error_is_bound": needed is None, **extra}


def test_the_ladder_goes_past_1024_samples_only_where_its_bound_is_under_the_target():
    """A bound under x100 says only that 1024 samples were not enough: the 4096 rung is rendered then, and
    not where a rung reached Volray's error or the bound already meets the target."""
    def rungs(seconds_per_sample: float, error_at):
        asked = []

        def rung(samples):
            asked.append(samples)
            return {"samples": samples, "seconds": samples * seconds_per_sample, "relative_rmse": error_at(samples)}
        return asked, rung

    def slow_noise(n):  # Monte Carlo noise: 3.1% at 256, 1.6% at 1024, 0.8% at 4096
        return 0.5 / n ** 0.5

    asked, rung = rungs(0.01, slow_noise)
    ladder, needed = match_cycles.climb(rung, 0.0125, 0.19)  # the bound at 1024 is x54
    assert asked == [4, 16, 64, 256, 1024, 4096] and needed["samples"] == 4096
    asked, rung = rungs(0.01, slow_noise)
    ladder, needed = match_cycles.climb(rung, 0.0125, 0.05)  # x205 at 1024: the bound meets the target
    assert asked[-1] == 1024 and needed is None
    asked, rung = rungs(0.01, slow_noise)
    ladder, needed = match_cycles.climb(rung, 0.035, 0.19)  # reached at 256 samples
    assert asked[-1] == 1024 and needed["samples"] == 256
    asked, rung = rungs(0.01, lambda n: 0.5)  # never reaches it: the bound from the last rung
    ladder, needed = match_cycles.climb(rung, 0.0125, 0.19)
    assert ladder[-1]["samples"] == 4096 and needed is None


def line_of(text: str, scene: str) -> list[str]:
    line = next(x for x in text.splitlines() if x.startswith(f"| {scene} |"))
    return [cell.strip() for cell in line.strip("|").split("|")]


def test_targets_are_judged_only_against_a_quiet_reference():
    text = match_cycles.report([row("quiet_good", 0.02, 0.01, 0.005, {"samples": 256, "seconds": 7.5}),
                                row("quiet_bad", 0.05, 0.001, 0.005),
                                row("noisy", 0.04, 0.001, 0.03)], HOST)
    assert line_of(text, "quiet_good")[10] == "met"
    assert line_of(text, "quiet_bad")[10] == "missed"
    assert line_of(text, "noisy")[10].startswith("luminance met; RMSE not judged (the reference's noise is 3.0%)")
    good, bad = line_of(text, "quiet_good"), line_of(text, "quiet_bad")
    assert good[8:10] == ["256", "x150"] and bad[8:10] == ["> 1024", ">x150"], "a bound when no rung gets there"
    # the model's own error: sqrt(4%^2 - 3%^2) = 2.65%
    assert line_of(text, "noisy")[11] == "2.65%"
    assert good[6] == "0.020", "the engine's own seconds"


def test_rows_measured_on_two_dates_say_so():
    text = match_cycles.report([row("a", 0.01, 0.0, 0.005, measured="2026-12-21"),
                                row("b", 0.01, 0.0, 0.005, measured="2026-12-22")], HOST)
    assert "measured 2026-12-21 to 2026-12-22 (per scene in the JSON)" in text


@pytest.mark.skipif(not (ROOT / "docs" / "results" / "cycles-match.json").exists(), reason="no committed run")
def test_the_committed_report_is_its_json_and_covers_every_scene():
    data = json.loads((ROOT / "docs" / "results" / "cycles-match.json").read_text(encoding="utf-8"))
    assert [r["scene"] for r in data["rows"]] == list(match_cycles.SCENES)
    assert (ROOT / "docs" / "results" / "cycles-match.md").read_text(encoding="utf-8") == \
        match_cycles.report(data["rows"], data["host"])
    for r in data["rows"]:
        for side in ("cycles", "volray", "diff"):
            assert (ROOT / "docs" / "results" / f"match_{r['scene']}_{side}.png").exists()


def test_the_fire_report_judges_each_target():
    still = {"first_s": 2.5, "later_s": 0.8, "later_all_s": [0.8]}
    lit = {"coarse_s": 0.04, "refined_s": 0.3, "coarse_size": [480, 270], "refined_variant": "FAST"}
    dark = {"coarse_s": 0.03, "refined_s": 0.2}
    data = {"host": HOST, "size": [1920, 1080], "first_warm_cache_s": 1.5,
            "device": {"name": "cpu", "platform": "PoCL", "version": "3.0"},
            "settings": {"defaults": {"step": 0.5, "ert_threshold": 0.98, "f12": still, "viewport_shadowed": lit,
                                      "viewport_unshadowed": dark},
                         "slow": {"step": 0.25, "ert_threshold": 0.999, "f12": {**still, "later_s": 1.2},
                                  "viewport_shadowed": {**lit, "refined_s": 0.5, "coarse_s": 0.06},
                                  "viewport_unshadowed": dark}}}
    text = fire_engine.report(data)
    assert "| 1.50 |" in line_of_fire(text, "defaults") and "later met, first met, ratio met, coarse met" in text
    assert "later missed, first met, ratio missed, coarse missed" in text
    assert "the first render took 1.50 s" in text


def line_of_fire(text: str, name: str) -> str:
    return next(x for x in text.splitlines() if x.startswith(f"| {name} "))
