"""`make demo`'s script end to end on tiny samples: images, table, JSON and a .blend that reopens."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from addon.core.measure.images import decode_png_rgba8

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.blender


def test_demo_writes_everything(tmp_path):
    out = tmp_path / "demo"
    # A Blender user folder of its own: the session's may hold extensions other tests installed, whose
    # bundled wheels would shadow this environment's.
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    proc = subprocess.run([sys.executable, str(ROOT / "samples" / "demo.py"), "--out", str(out), "--n", "32",
                           "--size", "32"], capture_output=True, text=True, timeout=900, cwd=ROOT, check=False,
                          env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    assert {v["name"] for v in results["volumes"]} == {"engine", "plate", "abdomen"}
    assert len(results["runs"]) == 18
    for row in results["runs"]:
        png = decode_png_rgba8(Path(row["image"]).read_bytes())
        assert png.shape == (32, 32, 4) and png[..., 3].max() > 0, row["image"]
    table = (out / "table.md").read_text()
    assert "| TVS |" in table and "Table 2" in table
    # A fresh Blender with Volray enabled, as a user opening the file would have it.
    check = ("import sys, json; sys.path.insert(0, {!r}); from demo import start_blender; bpy = start_blender(); "
             "bpy.ops.wm.open_mainfile(filepath={!r}); s = bpy.context.scene; "
             "print(json.dumps([[r.variant for r in s.volray_results.runs], "
             "sorted(i.name for i in bpy.data.images if i.name.startswith('Volray')), "
             "sorted(o.name for o in bpy.data.objects if o.type == 'VOLUME')]))"
             ).format(str(ROOT / "samples"), str(out / "demo.blend"))
    reopened = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=300,
                              check=False, env=env)
    assert reopened.returncode == 0, reopened.stderr[-2000:]
    variants, images, objects = json.loads(reopened.stdout.strip().splitlines()[-1])
    assert variants.count("RBDV") == 3 and len(images) == 18 and objects == ["abdomen", "engine", "plate"]
