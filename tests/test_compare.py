"""``make compare`` (``bench/compare*.py``): Volray against VTK, the numbers and the files it writes.

The suite's environment has no VTK, so a fake peer stands in for ``VtkView``
where the measurement itself is under test; what depends on numbers alone (the
RMSE, the geometric mean, the target's wording) is tested on given numbers, and
the bad-input path on real files.  One test runs the real VTK where it imports
(``.venv-bench``).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from addon.core.measure.images import decode_png_rgba8
from bench import compare, compare_cli, peers_vtk
from bench.report_compare import DIFFERENCES, compare_md

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------- numbers alone


def test_rmse_of_known_images():
    a = np.zeros((4, 5, 3))
    assert compare.rmse(a, a) == 0.0
    assert compare.rmse(a, np.ones_like(a)) == pytest.approx(1.0)
    b = a.copy()
    b[0, 0, 0] = 0.6  # one of 60 values off by 0.6: sqrt(0.36 / 60)
    assert compare.rmse(a, b) == pytest.approx(np.sqrt(0.36 / 60))
    with pytest.raises(ValueError, match="shape"):
        compare.rmse(a, np.zeros((5, 4, 3)))


def test_linear_rgb_is_the_premultiplied_composite_over_black():
    image = np.array([[[0.2, 0.1, 0.05, 0.5], [np.nan, 2.0, -1.0, 1.0]]], dtype=np.float32)
    rgb = compare.linear_rgb(image)
    assert rgb.shape == (1, 2, 3)
    np.testing.assert_allclose(rgb[0, 0], [0.2, 0.1, 0.05], rtol=1e-6)  # no division by alpha, no curve
    np.testing.assert_array_equal(rgb[0, 1], [0.0, 1.0, 0.0])  # NaN black, clipped to 0..1
    png = compare.to_png_rgba8(rgb)
    assert png.dtype == np.uint8 and png[0, 0].tolist() == [51, 26, 13, 255]


def _row(volume: str, vtk_s: float, best_s: float, rmse: float = 0.05) -> dict:
    variants = {v: {"kernel_s": best_s * (3 if v == "BVR" else 1), "wall_s": best_s * 1.5, "kernel_all_s": [best_s],
                    "wall_all_s": [best_s], "alternated_with_vtk": v in compare.ALTERNATED}
                for v in compare.ALL_VARIANTS}
    return {"volume": volume, "shape": [8, 16, 16], "vtk_s": vtk_s, "vtk_first_s": 0.5, "vtk": {"threads": 2},
            "best_variant": "FAST", "best_s": best_s, "best_wall_s": best_s * 1.5, "ratio": vtk_s / best_s,
            "ratio_wall": vtk_s / best_s / 1.5, "bvr_ratio": vtk_s / best_s / 3, "image_rmse": rmse,
            "rmse_by_variant": dict.fromkeys(compare.ALL_VARIANTS, rmse), "variants": variants, "rounds": 3}


def test_geomean_and_target_from_given_numbers():
    rows = [_row("a", 0.4, 0.1), _row("b", 0.1, 0.1)]  # x4 and x1: geometric mean x2
    s = compare.summary(rows)
    assert s["geomean_ratio"] == pytest.approx(2.0)
    assert s["met_on"] == ["a"] and s["missed_on"] == ["b"] and not s["all_met"]
    assert s["per_volume"]["a"].startswith("met (x4.00")
    assert s["per_volume"]["b"] == "missed: x1.00 is 50% of x2 (Volray needs 2.00x more speed)"
    assert compare.geomean([]) is None and compare.verdict(None) == "not measured"
    assert compare.summary([_row("c", 0.5, 0.1)])["all_met"]


def test_markdown_has_the_table_the_mean_the_target_and_the_reasons():
    rows = [_row("engine", 0.08, 0.05, rmse=0.0312), _row("abdomen", 0.25, 0.36)]
    result = {"rows": rows, "summary": compare.summary(rows), "device": {"name": "cpu", "type": "CPU"},
              "machine": {"cpu": "Test CPU", "cores": 2, "date": "2026-01-01"}, "rounds": 3,
              "settings": {"width": 512, "height": 512, "step": 0.5, "transfer_function": "preset_for(volume)",
                           "camera": "Camera.orbit_volume(volume)"}, "colour_space": compare.COLOUR_SPACE}
    assert "After a switch" not in compare_md(result)  # rows measured before the switch renders: no table
    rows[0]["switch"] = {"vtk_s": 0.12, "vtk_all_s": [0.12], "volray_variant": "FAST", "volray_s": 0.075,
                         "volray_all_s": [0.075], "ratio": 1.6}
    text = compare_md(result)
    assert "#### After a switch" in text
    assert "| engine | 0.1200 | 0.0800 | 1.50 | FAST | 0.0750 | 0.0500 | 1.50 | 1.60 |" in text
    assert "| engine | 8x16x16 | 0.0800 | 0.500 | FAST | 0.0500 |" in text
    assert "| 1.60 |" in text and "0.0312" in text
    mean = np.sqrt(0.08 / 0.05 * 0.25 / 0.36)
    assert f"Geometric mean of VTK / best over 2 volume(s): x{mean:.2f}." in text
    assert "**not met** (met on 0 of 2)" in text and f"{mean / 2 * 100:.0f}% of x2" in text
    assert compare.COLOUR_SPACE in text and "| FAST (alternated) |" in text
    assert all(d in text for d in DIFFERENCES) and "sRGB" in text and "Gradient estimation" in text


# ---------------------------------------------------------------------------------- the command


def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, monkeypatch, capsys):
    monkeypatch.setattr(compare_cli, "have_vtk", lambda: True)  # get past the VTK check to the readers
    out = tmp_path / "out"
    broken = tmp_path / "broken.nrrd"
    broken.write_bytes(b"not a nrrd header\n\x00\x01")
    for volume in (str(tmp_path / "missing.nii.gz"), str(broken)):
        assert compare_cli.main([volume, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("make compare: error: ") and err.count("\n") == 1, err
        assert not out.exists()
    assert compare_cli.main(["sample:engine:8", "--rounds", "0", "--out", str(out)]) == 2
    assert compare_cli.main(["--out", str(out)]) == 2  # no volume at all: argparse's one line
    assert not out.exists()


def test_without_vtk_it_says_where_vtk_is(tmp_path: Path, monkeypatch, capsys):
    monkeypatch.setattr(compare_cli, "have_vtk", lambda: False)
    assert compare_cli.main(["sample:engine:8", "--out", str(tmp_path / "o")]) == 2
    assert ".venv-bench" in capsys.readouterr().err and not (tmp_path / "o").exists()


class FakeView:
    """Stands in for :class:`bench.peers_vtk.VtkView`: a fixed time and a flat grey image; records the order."""

    calls: ClassVar[list[str]] = []

    def __init__(self, volume, tf, camera, settings) -> None:
        self.shape = (settings.height, settings.width, 3)
        self.renders = 0

    def render(self) -> float:
        """0.5 s the first time, then 0.4 s (a switch render) and 0.25 s (the timed one) by turns."""
        FakeView.calls.append("vtk")
        self.renders += 1
        return 0.5 if self.renders == 1 else (0.4 if self.renders % 2 == 0 else 0.25)

    def image(self) -> np.ndarray:
        return np.full(self.shape, 0.1)

    def info(self) -> dict:
        return {"threads": 1, "vtk_version": "fake", "window": "none"}

    def close(self) -> None:
        FakeView.calls.append("close")


@pytest.fixture()
def fake_vtk(monkeypatch):
    pytest.importorskip("pyopencl", reason="Volray's side needs OpenCL (make setup)")
    monkeypatch.setattr(compare_cli, "have_vtk", lambda: True)
    monkeypatch.setattr(peers_vtk, "VtkView", FakeView)
    FakeView.calls = []


def test_the_command_writes_json_and_markdown(tmp_path: Path, fake_vtk):
    out = tmp_path / "compare"
    rc = compare_cli.main(["sample:engine:12", "sample:metal_plate:12", "--size", "16", "--rounds", "2",
                           "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "compare.json").read_text())
    assert [r["volume"] for r in data["rows"]] == ["engine_like", "metal_plate"]
    # one untimed render, then per round a switch render (after Volray's) and the timed one (after VTK's own)
    assert FakeView.calls == (["vtk"] * 5 + ["close"]) * 2
    for row in data["rows"]:
        times = {v: row["variants"][v]["kernel_s"] for v in compare.ALL_VARIANTS}
        assert row["best_variant"] == min(times, key=times.get) and row["best_s"] == times[row["best_variant"]]
        assert row["vtk_s"] == 0.25 and row["ratio"] == pytest.approx(0.25 / row["best_s"])
        assert row["shape"] == [12, 12, 12] and len(row["vtk_all_s"]) == 2
        assert row["vtk_first_s"] == 0.5 and row["switch"]["vtk_all_s"] == [0.4, 0.4]  # kept apart, not timed
        assert len(row["switch"]["volray_all_s"]) == 2 and row["switch"]["volray_variant"] == "FAST"
        assert row["switch"]["ratio"] == pytest.approx(0.4 / row["switch"]["volray_s"])
        assert all(len(row["variants"][v]["kernel_all_s"]) == 2 for v in compare.ALL_VARIANTS)
        assert all((out / name).is_file() for name in row["png"].values())
        ours = decode_png_rgba8((out / row["png"]["volray"]).read_bytes())[..., :3] / 255.0  # the best variant's
        assert ours.max() > 0.1  # a picture, not black
        assert row["image_rmse"] == pytest.approx(compare.rmse(ours, np.full_like(ours, 0.1)), abs=4e-3)
    assert data["summary"]["geomean_ratio"] == pytest.approx(compare.geomean([r["ratio"] for r in data["rows"]]))
    assert {"device", "machine", "date", "settings", "colour_space"} <= set(data)
    assert data["settings"]["width"] == 16 and data["settings"]["step"] == 0.5
    text = (out / "compare.md").read_text()
    assert "| engine_like | 12x12x12 |" in text and "Geometric mean" in text and "What still differs" in text


# ---------------------------------------------------------------------------------- the real VTK


@pytest.mark.skipif(importlib.util.find_spec("vtk") is None, reason="VTK lives in .venv-bench (make compare)")
def test_real_vtk_renders_the_same_picture(tmp_path: Path):
    """The two images agree better than with VTK's picture turned upside down, and within a loose bound."""
    pytest.importorskip("pyopencl")
    from addon.core.render.settings import RenderSettings
    from addon.core.volumes.phantoms import make_sample

    volume = make_sample("engine", 32)
    result = compare.compare_volumes([("engine", volume)], RenderSettings(width=64, height=64, step=0.5), rounds=1,
                                     out=tmp_path)
    row = result["rows"][0]
    assert row["vtk_s"] > 0 and row["vtk"]["vtk_version"]
    vtk_img = decode_png_rgba8((tmp_path / row["png"]["vtk"]).read_bytes())[..., :3] / 255.0
    ours = decode_png_rgba8((tmp_path / row["png"]["volray"]).read_bytes())[..., :3] / 255.0
    assert vtk_img.max() > 0.05 and ours.max() > 0.05
    assert row["image_rmse"] < min(0.15, compare.rmse(ours, vtk_img[::-1]))


def test_bench_environment_pins_volray_as_dot_venv_does():
    """.venv-bench runs Volray too: the extension's pins and the same PoCL as .venv, nothing pinned twice apart."""
    def pins(name: str) -> dict[str, str]:
        lines = [line.split("#", 1)[0].strip() for line in (ROOT / name).read_text().splitlines()]
        return dict(line.split("==", 1) for line in lines if "==" in line)

    text = (ROOT / "requirements-bench.txt").read_text()
    assert "-r requirements-extension.txt" in text.splitlines()
    bench, dev, ext = pins("requirements-bench.txt"), pins("requirements-dev.txt"), pins("requirements-extension.txt")
    assert bench["pocl-binary-distribution"] == dev["pocl-binary-distribution"]
    assert "pyopencl" in ext and not set(bench) & set(ext)  # each of the extension's pins comes from its file
