"""samples/render.py as users run it: files in, PNGs and the documented JSON out, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from addon.core.measure.images import decode_png_rgba8

ROOT = Path(__file__).resolve().parents[1]
ENGINE = ROOT.parent / "shared" / "data" / "engine_ct" / "engine.npy"
RUN_KEYS = {"volume", "variant", "sequential_s", "parallel_s", "speedup", "rmse", "max_abs_error", "psnr_db",
            "samples_taken", "samples_shaded", "bricks_skipped", "rays_terminated", "image"}
VOLUME_KEYS = {"name", "shape", "spacing", "value_range", "evic"}


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "samples" / "render.py"), *args], capture_output=True,
                          text=True, timeout=600, cwd=ROOT, check=False)


def check_results(path: Path, volumes: int, variants: set[str]) -> dict:
    results = json.loads(path.read_text())
    assert {"settings", "devices", "volumes", "runs"} <= set(results)
    assert len(results["volumes"]) == volumes and all(VOLUME_KEYS <= set(v) for v in results["volumes"])
    assert {r["variant"] for r in results["runs"]} == variants
    for row in results["runs"]:
        assert RUN_KEYS <= set(row)
        png = decode_png_rgba8(Path(row["image"]).read_bytes())
        assert png[..., 3].max() > 0, f"{row['image']} is blank"
    return results


def test_sample_with_reference_and_sequential(tmp_path):
    proc = run("sample:thin_shell:32", "--variants", "all", "--size", "32", "32", "--reference", "--repeats", "1",
               "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    results = check_results(tmp_path / "results.json", 1, {"BVR", "ERT", "ESS", "TVS", "RBDV", "DELAY", "FAST"})
    rows = {r["variant"]: r for r in results["runs"]}
    assert rows["BVR"]["psnr_db"] > 100 and rows["BVR"]["speedup"] > 0
    assert rows["ESS"]["bricks_skipped"] > 0
    assert results["devices"]["sequential"]["available"]


@pytest.mark.skipif(not ENGINE.exists(), reason="../shared/data/engine_ct/engine.npy is not present")
def test_engine_ct(tmp_path):
    out = tmp_path / "engine"
    proc = run(str(ENGINE), "--variants", "BVR,FAST", "--size", "48", "48", "--no-sequential", "--repeats", "1",
               "--transfer", "industrial-ct", "--out", str(out), "--json", str(tmp_path / "engine.json"))
    assert proc.returncode == 0, proc.stderr
    results = check_results(tmp_path / "engine.json", 1, {"BVR", "FAST"})
    assert results["volumes"][0]["shape"] == [128, 256, 256]
    assert results["volumes"][0]["shading_model"] == "transfer function"
    assert all(r["sequential_s"] is None and r["speedup"] is None for r in results["runs"])


@pytest.mark.parametrize("args, message", [
    (["/no/such/file.nii"], "file.nii"),
    (["sample:thin_shell:16", "--variants", "XYZ"], "unknown variant"),
    (["sample:thin_shell:16", "--transfer", "no-such-preset"], "unknown transfer function"),
    (["sample:thin_shell:16", "--size", "0", "16"], "width"),
    (["sample:thin_shell:16", "--step", "0"], "step"),
    (["sample:thin_shell:16", "--camera", "orbit:x"], "--camera"),
    (["sample:nothing:16"], "nothing"),
])
def test_bad_input_gives_one_line_and_writes_nothing(tmp_path, args, message):
    proc = run(*args, "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()
