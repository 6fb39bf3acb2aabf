"""Volray's command line (``addon/core/cli.py``): render, benchmark and evic, one-line errors.

The same function runs as ``blender --command volray`` from the installed zip (tested through the
real binary in ``tests/real_blender``) and behind ``samples/render.py``.
"""

from __future__ import annotations

import json

import numpy as np

from addon.core.cli import main


def shell_file(tmp_path) -> str:
    n = 24
    z, y, x = np.mgrid[:n, :n, :n]
    r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2)
    path = tmp_path / "shell.npy"
    np.save(path, (np.clip(1 - np.abs(r - 8) / 2, 0, 1) * 200).astype(np.uint8))
    return str(path)


def test_render_writes_one_image_per_variant_and_the_results(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["render", shell_file(tmp_path), "--variants", "FAST,BVR", "--size", "32", "24", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert [r["variant"] for r in results["runs"]] == ["BVR", "FAST"]
    assert all(r["sequential_s"] is None for r in results["runs"]), "render has no sequential baseline"
    assert (out / "shell_FAST.png").exists() and (out / "shell_BVR.png").exists()
    assert "wrote" in capsys.readouterr().out


def test_benchmark_times_the_baseline_too(tmp_path):
    out = tmp_path / "bench"
    assert main(["benchmark", shell_file(tmp_path), "--variants", "FAST", "--size", "16", "16", "--repeats", "1",
                 "--out", str(out)]) == 0
    row = json.loads((out / "results.json").read_text())["runs"][0]
    assert row["sequential_s"] > 0 and row["speedup"] > 0


def test_evic_prints_json(tmp_path, capsys):
    assert main(["evic", shell_file(tmp_path), "--intensities", "raw", "--json", str(tmp_path / "e.json")]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["volume"] == "shell" and rows[0]["value"] > 0 and rows[0]["options"]["intensities"] == "raw"
    assert json.loads((tmp_path / "e.json").read_text()) == rows


def test_bad_input_is_one_line_and_status_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "nothing"
    cases = [["render", str(tmp_path / "missing.npy"), "--out", str(out)],
             ["render", shell_file(tmp_path), "--variants", "WARP", "--out", str(out)],
             ["evic", str(tmp_path / "missing.nrrd")],
             ["frobnicate"],
             ["render", shell_file(tmp_path), "--size", "0", "10", "--out", str(out)],
             ["render", shell_file(tmp_path), "--device", "no-such-device-anywhere", "--out", str(out)]]
    for argv in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "error:" in err, (argv, err)
    assert not out.exists()


def test_a_raw_file_needs_its_layout_on_the_command_line(tmp_path, capsys):
    data = np.random.default_rng(7).integers(0, 1000, (6, 5, 4)).astype(">u2")
    path = tmp_path / "scan.raw"
    data.tofile(path)
    assert main(["evic", str(path)]) == 2
    assert "give --raw-shape Z Y X" in capsys.readouterr().err
    assert main(["evic", str(path), "--raw-shape", "6", "5", "4", "--raw-dtype", "uint16", "--raw-endian", "big",
                 "--grid", "density"]) == 0, "--grid is for VDB files only: the raw reader never sees it"
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["shape"] == [6, 5, 4] and rows[0]["value"] > 0


def test_outputs_that_cannot_be_written_are_refused_before_any_image(tmp_path, capsys):
    volume = shell_file(tmp_path)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert main(["render", volume, "--size", "8", "8", "--out", str(blocker)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    out = tmp_path / "out"
    assert main(["render", volume, "--size", "8", "8", "--out", str(out), "--json", str(tmp_path)]) == 2
    assert "is a folder: give a file name" in capsys.readouterr().err and not out.exists()
    assert main(["evic", volume, "--json", str(blocker / "e.json")]) == 2


def test_help_is_status_0(capsys):
    assert main(["--help"]) == 0 and main(["render", "--help"]) == 0
    assert "--raw-shape" in capsys.readouterr().out
