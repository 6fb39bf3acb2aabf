"""AUTO: it measures the scene, picks a variant and brick size, and says why."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.look.transfer import TransferFunction
from addon.core.opencl.devices import choose_device
from addon.core.render.auto import bricks_in_view
from addon.core.render.camera import Camera
from addon.core.render.renderer import Renderer
from addon.core.render.settings import RenderSettings, parse_variants
from addon.core.volumes.volume import Volume
from tests.volumes import TF, shell

S = RenderSettings(width=24, height=24)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(choose_device().device)


def test_sparse_scene_gets_fast_with_reasons(renderer):
    volume = shell(32)
    result = renderer.render(volume, TF, Camera.orbit_volume(volume), S, "AUTO")
    assert result.variant == "AUTO" and result.auto["variant"] == "FAST"
    assert result.auto["measured"]["occupancy_8"] < 0.95
    assert any("empty space skipping pays" in r for r in result.auto["reasons"])
    assert result.counters["bricks_skipped"] > 0
    fast = renderer.render(volume, TF, Camera.orbit_volume(volume), S.with_(brick=result.auto["brick"]), "FAST")
    assert np.abs(result.image - fast.image).max() == 0.0


def test_dense_scene_gets_ert(renderer):
    rng = np.random.default_rng(1)
    volume = Volume(rng.uniform(0.5, 1.0, (24, 24, 24)).astype(np.float32), value_range=(0.0, 1.0))
    tf = TransferFunction(points=((0.0, 1, 1, 1, 0.05), (1.0, 1, 1, 1, 0.3)))
    result = renderer.render(volume, tf, Camera.orbit_volume(volume), S, "AUTO")
    assert result.auto["variant"] == "ERT"
    assert result.auto["measured"]["transparent_fraction"] == 0.0
    assert any("nothing to skip" in reason for reason in result.auto["reasons"])


def test_bricks_outside_the_frustum_are_not_counted(renderer):
    volume = shell(32)
    c = volume.center
    # A narrow view of one corner region: most bricks are outside the frustum.
    camera = Camera(tuple(c + (60.0, 0.0, 0.0)), tuple(c + (0.0, 10.0, 10.0)), fov_deg=8.0)
    basis = camera.basis(S.width, S.height)
    in_view = bricks_in_view(basis, volume, 8, (4, 4, 4))
    assert 0 < in_view.sum() < in_view.size
    everything = bricks_in_view(Camera.orbit_volume(volume).basis(S.width, S.height), volume, 8, (4, 4, 4))
    assert everything.all()


def test_transfer_change_rederives_visibility_not_ranges(renderer):
    volume = shell(32)
    camera = Camera.orbit_volume(volume)
    renderer.render(volume, TF, camera, S, "ESS")
    ranges, visibility = renderer.range_builds, renderer.visibility_builds
    other = TransferFunction(points=((0.0, 0, 0, 0, 0), (0.6, 0, 0, 0, 0), (1.0, 1, 1, 1, 0.8)))
    renderer.render(volume, other, camera, S, "ESS")
    assert renderer.range_builds == ranges and renderer.visibility_builds == visibility + 1
    renderer.render(volume, other, camera, S, "ESS")
    assert renderer.visibility_builds == visibility + 1


def test_all_means_every_kernel_and_auto_joins_when_named():
    assert parse_variants("all") == ["BVR", "ERT", "ESS", "TVS", "RBDV", "DELAY", "FAST"]
    assert parse_variants("all,auto")[-1] == "AUTO"
