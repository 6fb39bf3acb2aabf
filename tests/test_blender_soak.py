"""Staying up inside Blender: import/delete cycles and repeated renders without growing memory (heavy)."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.heavy]


def rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def test_50_import_delete_cycles_and_renders(clean_scene, tmp_path):
    import bpy

    rng = np.random.default_rng(0)
    paths = []
    for i in range(5):  # distinct content: each import writes its own cache file
        path = tmp_path / f"cube{i}.npy"
        np.save(path, (rng.random((24, 24, 24)) * 255).astype(np.uint8))
        paths.append(path)
    clean_scene.volray.width = clean_scene.volray.height = 24

    def cycle(path):
        assert bpy.ops.volray.import_volume(filepath=str(path)) == {"FINISHED"}
        assert bpy.ops.volray.render() == {"FINISHED"}
        obj = bpy.context.active_object
        data = obj.data
        bpy.data.objects.remove(obj)
        bpy.data.volumes.remove(data)

    for path in paths:  # warm every cache
        cycle(path)
    before = rss_mib()
    for i in range(50):
        cycle(paths[i % len(paths)])
    growth = rss_mib() - before
    assert len(bpy.data.volumes) == 0 and len(bpy.data.objects) == 0
    assert growth < 60.0, f"resident memory grew by {growth:.1f} MiB over 50 import/render/delete cycles"
