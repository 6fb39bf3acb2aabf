"""The material model: closed forms, the float64 reference, every variant and layout, the generated code.

Scenes are small boxes seen by an orthographic camera along -z (rays parallel to the z axis, one
chord length for every pixel), so each closed form holds per pixel.  Tolerances: against closed
forms the renderers' own discretisation (samples every step, trilinear reads); against the float64
reference of the same model, float32 and the shadow volumes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from addon.core.look import material as M
from addon.core.look.expressions import Grid, const, op
from addon.core.render.camera import Camera
from addon.core.render.lighting import Light, Lighting, World, phase_hg
from addon.core.render.material_reference import render_material_reference
from addon.core.render.material_scene import MaterialItem, render_material
from addon.core.render.settings import VARIANTS, RenderSettings
from addon.core.volumes.grids import GridStack
from addon.core.volumes.sparse import from_dense
from addon.core.volumes.volume import Volume

pytest.importorskip("pyopencl", reason="the material kernels need OpenCL (make setup)")


@pytest.fixture(scope="module")
def renderer():
    from addon.core.opencl.devices import choose_device
    from addon.core.render.renderer import Renderer

    return Renderer(choose_device().device)


def cube(n: int = 16, value: float = 1.0, name: str = "density") -> GridStack:
    return GridStack.single(Volume(np.full((n, n, n), value, np.float32), name="cube"), name)


def down(n: int = 16, projection: str = "orthographic") -> Camera:
    """Looking down -z at the centre of an n^3 box (index = world, spacing 1)."""
    c = (n - 1) / 2.0
    return Camera(position=(c, c, c + 10 * n), target=(c, c, c), up=(0, 1, 0), projection=projection,
                  ortho_height=0.5 * n)


S = RenderSettings(width=16, height=16, step=0.25)
NONE = Lighting()


def item(stack, material, name: str = "v") -> MaterialItem:
    return MaterialItem(stack, material, np.eye(4), name)


# ---------------------------------------------------------------- closed forms
@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_an_emitting_absorbing_cube_is_the_closed_form(renderer, layout):
    """E (1 - exp(-s L)) / s along a chord of length L, per colour: emission and absorption both follow the
    density grid (Cycles draws a volume only where its material reads a grid), so their ratio is constant
    along the ray, through the one voxel over which the grid falls to its background at the box's faces."""
    n, s = 16, 0.2
    mat = M.finish(M.add_shader(M.emission(const(1.0, 0.5, 0.25), op("MULTIPLY", const(2.0), Grid("density"))),
                                M.volume_absorption(const(0.0, 0.5, 0.75), op("MULTIPLY", const(s), Grid("density")))))
    sigma = s * np.array([1.0, 0.5, 0.25])  # (1 - Color) * Density
    expected = np.array([2.0, 1.0, 0.5]) * (1 - np.exp(-sigma * n)) / sigma
    res = render_material(renderer, [item(cube(n), mat)], NONE, down(n), S.with_(layout=layout), "BVR")
    np.testing.assert_allclose(res.image[8, 8, :3], expected, rtol=2e-4)
    np.testing.assert_allclose(res.transmittance[8, 8], np.exp(-sigma * n), rtol=2e-4)
    ref, trans = render_material_reference([item(cube(n), mat)], NONE, down(n), S)
    np.testing.assert_allclose(ref[8, 8, :3], expected, rtol=1e-9)
    np.testing.assert_allclose(trans[8, 8], np.exp(-sigma * n), rtol=1e-9)


def test_absorption_in_front_of_the_world_lets_it_through_per_colour(renderer):
    """W exp(-s L): chromatic absorption needs the transmittance per colour, not one alpha."""
    from addon.blender.frame import to_result

    n, s = 16, 0.1
    mat = M.finish(M.volume_absorption(const(0.2, 0.6, 0.9), op("MULTIPLY", const(s), Grid("density"))))
    world = np.array([1.0, 0.8, 0.5], np.float32)
    res = render_material(renderer, [item(cube(n), mat)], NONE, down(n), S, "FAST")
    pixels = to_result(res.image, None, world, res.transmittance).reshape(16, 16, 4)[::-1]
    expected = world * np.exp(-s * (1 - np.array([0.2, 0.6, 0.9])) * n)
    np.testing.assert_allclose(pixels[8, 8, :3], expected, rtol=2e-4)
    grey = to_result(res.image, None, world).reshape(16, 16, 4)[::-1]  # 1 - alpha would be wrong here
    assert np.abs(grey[8, 8, :3] - expected).max() > 0.05


def test_a_density_grid_times_density(renderer):
    """sigma_t = Density * grid: a ramp along x gives exp(-Density g(x) L) per column."""
    n = 16
    g = np.broadcast_to(np.linspace(0.0, 1.0, n, dtype=np.float32)[None, None, :], (n, n, n)).copy()
    stack = GridStack.single(Volume(g, name="ramp"))
    mat = M.finish(M.principled_volume({"Density": const(0.3), "Color": const(0.0, 0.0, 0.0),
                                        "Density Attribute": "density"}))
    res = render_material(renderer, [item(stack, mat)], NONE, down(n), S, "BVR")
    # each pixel's column in index coordinates: the view is 8 wide around the box's centre
    x = (n - 1) / 2 + 4.0 * (2 * (np.arange(16) + 0.5) / 16 - 1)
    expected = np.exp(-0.3 * np.interp(x, np.arange(n), np.linspace(0, 1, n)) * n)
    np.testing.assert_allclose(res.transmittance[8, 1:-1, 0], expected[1:-1], rtol=2e-3)


def _slab(n: int = 32, thickness: int = 4, rho: float = 0.05):
    d = np.zeros((n, n, n), np.float32)
    mid = n // 2
    d[mid - thickness // 2: mid + thickness // 2] = 1.0
    return GridStack.single(Volume(d, name="slab")), rho, thickness


@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_a_thin_slab_lit_by_a_sun(renderer, layout):
    """Single scattering of a sun of irradiance S at cos mu to the slab's normal, seen along the normal:
    L = sigma S p (1 - exp(-sigma d (1 + 1/mu))) / (sigma (1 + 1/mu)), exactly for an infinite slab (the
    centre pixels of a wide one)."""
    stack, rho, d = _slab()
    mat = M.finish(M.volume_scatter(const(1.0, 1.0, 1.0), op("MULTIPLY", const(rho), Grid("density")), const(0.0)))
    theta = math.radians(40.0)
    sun = Light("SUN", (2.0, 2.0, 2.0), direction=(-math.sin(theta), 0.0, -math.cos(theta)))  # from the camera's side
    mu = math.cos(theta)
    sigma = rho
    k = 1.0 + 1.0 / mu
    cos_scatter = float(np.dot(-np.asarray(sun.direction), (0.0, 0.0, -1.0)))
    expected = sigma * 2.0 * phase_hg(cos_scatter, 0.0) * (1 - math.exp(-sigma * d * k)) / (sigma * k)
    settings = RenderSettings(width=8, height=8, step=0.25, layout=layout)
    res = render_material(renderer, [item(stack, mat)], Lighting((sun,)), down(32), settings, "TVS")
    centre = res.image[3:5, 3:5, :3]
    np.testing.assert_allclose(centre, expected, rtol=0.03)  # the shadow volume's 64 points across


def test_forward_scattering_against_backward(renderer):
    """With g = 0.7 a sun behind the slab (towards the camera) scatters p(cos)/p(-cos) times more than one in
    front, at the same angle and the same paths (an optically thin slab)."""
    stack, rho, _d = _slab(rho=0.01)
    g = 0.7
    mat = M.finish(M.volume_scatter(const(1.0, 1.0, 1.0), op("MULTIPLY", const(rho), Grid("density")), const(g)))
    theta = math.radians(30.0)
    front = Light("SUN", (1, 1, 1), direction=(-math.sin(theta), 0.0, -math.cos(theta)))
    behind = Light("SUN", (1, 1, 1), direction=(-math.sin(theta), 0.0, math.cos(theta)))
    settings = RenderSettings(width=8, height=8, step=0.25)
    a = render_material(renderer, [item(stack, mat)], Lighting((behind,)), down(32), settings, "FAST").image[4, 4, 0]
    b = render_material(renderer, [item(stack, mat)], Lighting((front,)), down(32), settings, "FAST").image[4, 4, 0]
    ray = np.array([0.0, 0.0, -1.0])
    expected = phase_hg(np.dot(-np.asarray(behind.direction), ray), g) / phase_hg(np.dot(-np.asarray(front.direction), ray), g)
    assert expected > 10
    assert a / b == pytest.approx(float(expected), rel=0.03)


def test_a_blobs_shadow_falls_on_the_slab_behind_it(renderer):
    """A dense ball between a sun (from +z, behind the camera) and a thin receiving slab: the slab is
    darker where the ball shadows it, by the ball's transmittance, as the float64 reference has it."""
    n = 32
    z, y, x = np.mgrid[:n, :n, :n]
    ball = (((x - 15.5) ** 2 + (y - 15.5) ** 2 + (z - 22) ** 2) < 36).astype(np.float32) * 4.0
    slab = ((z >= 6) & (z < 9)).astype(np.float32) * 0.05
    stack = GridStack.single(Volume(ball + slab, name="scene"))
    mat = M.finish(M.volume_scatter(const(1.0, 1.0, 1.0), Grid("density"), const(0.0)))
    sun = Light("SUN", (3, 3, 3), direction=(0.0, 0.0, -1.0))
    cam = Camera(position=(15.5, 15.5, -200.0), target=(15.5, 15.5, 15.5), up=(0, 1, 0), projection="orthographic",
                 ortho_height=16.0)  # from below: the slab in front, the ball behind it, lit from above
    settings = RenderSettings(width=16, height=16, step=0.5)
    res = render_material(renderer, [item(stack, mat)], Lighting((sun,)), cam, settings, "FAST")
    ref, _ = render_material_reference([item(stack, mat)], Lighting((sun,)), cam, settings, ert=True)
    assert res.image[8, 8, 0] < 0.5 * res.image[8, 1, 0]  # in the shadow, against outside it
    np.testing.assert_allclose(res.image[..., :3], ref[..., :3], atol=0.02 * ref[..., :3].max())


# ---------------------------------------------------------------- every variant, both layouts, the reference
def _smoke():
    n = 32
    z, y, x = np.mgrid[:n, :n, :n]
    r = np.sqrt((x - 15.5) ** 2 + (y - 15.5) ** 2 + (z - 15.5) ** 2)
    dens = np.clip(1 - r / 8, 0, 1).astype(np.float32)  # a ball in empty space: bricks to skip
    temp = np.clip(1.4 - r / 6, 0, None).astype(np.float32)
    stack = GridStack({"density": Volume(dens, name="d"), "temperature": Volume(temp, name="t")})
    mat = M.finish(M.principled_volume({"Density": const(2.0), "Color": const(0.9, 0.7, 0.5),
                                        "Anisotropy": const(0.3), "Blackbody Intensity": const(1.0),
                                        "Temperature": const(2000.0), "Density Attribute": "density",
                                        "Temperature Attribute": "temperature"}), "fire")
    lighting = Lighting((Light("SUN", (2.0, 2.0, 2.0), direction=(-0.6, -0.3, -0.7)),
                         Light("POINT", (900.0, 600.0, 300.0), position=(40.0, 5.0, 20.0)),
                         Light("SPOT", (900.0, 900.0, 900.0), position=(15.5, -30.0, 15.5), direction=(0, 1, 0),
                               spot_size=math.radians(30), spot_blend=0.3),
                         Light("AREA", (400.0, 400.0, 400.0), position=(15.5, 15.5, 48.0), direction=(0, 0, -1))),
                        World((0.1, 0.15, 0.2)))
    return stack, mat, lighting


@pytest.fixture(scope="module")
def smoke_reference():
    stack, mat, lighting = _smoke()
    cam = Camera.orbit_volume(stack.grids["density"], 35, 20)
    settings = RenderSettings(width=12, height=12, step=0.5)
    ref = render_material_reference([item(stack, mat)], lighting, cam, settings)
    ert = render_material_reference([item(stack, mat)], lighting, cam, settings, ert=True)
    return stack, mat, lighting, cam, settings, ref, ert


@pytest.mark.parametrize("layout", ["dense", "sparse"])
@pytest.mark.parametrize("variant", [*VARIANTS, "AUTO", "SCENE"])
def test_every_variant_meets_the_float64_reference(renderer, smoke_reference, variant, layout):
    stack, mat, lighting, cam, settings, ref, ert = smoke_reference
    res = render_material(renderer, [item(stack, mat)], lighting, cam, settings.with_(layout=layout), variant)
    terminates = variant in ("ERT", "FAST", "AUTO", "SCENE")
    image, trans = ert if terminates else ref
    peak = image[..., :3].max()
    assert peak > 0.1
    err = np.abs(res.image[..., :3] - image[..., :3])
    assert err.max() <= 0.02 * peak, f"{variant} {layout}: {err.max():.4f} of {peak:.3f}"
    assert np.abs(res.transmittance - trans).max() <= 2e-3
    c = res.counters
    if variant in ("ESS", "FAST", "AUTO", "SCENE"):
        assert c["bricks_skipped"] > 0 or c["rays_launched"] < settings.width * settings.height
    if variant in ("TVS", "RBDV", "DELAY", "FAST", "AUTO", "SCENE"):
        assert c["samples_shaded"] < c["samples_taken"]
    if variant == "BVR":
        assert c["samples_shaded"] == c["samples_taken"]


def test_skipping_changes_nothing_but_the_work(renderer, smoke_reference):
    """ESS, TVS and RBDV render BVR's image (to float32's noise), with fewer samples or less shading."""
    stack, mat, lighting, cam, settings, _ref, _ert = smoke_reference
    base = render_material(renderer, [item(stack, mat)], lighting, cam, settings, "BVR")
    for variant in ("ESS", "TVS", "RBDV", "DELAY"):
        other = render_material(renderer, [item(stack, mat)], lighting, cam, settings, variant)
        np.testing.assert_allclose(other.image, base.image, atol=2e-5)
    ess = render_material(renderer, [item(stack, mat)], lighting, cam, settings, "ESS")
    assert ess.counters["samples_taken"] < base.counters["samples_taken"]


def test_a_volume_whose_transform_is_not_a_finite_similarity_is_refused():
    """As a transfer-function volume's is (scene.local_frame): one clear line, before any render."""
    from addon.core.errors import CameraError

    mat = M.finish(M.volume_absorption(const(0.5), Grid("density")))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(CameraError, match="volume 'nan': its transform must be a finite 4x4 matrix"):
        MaterialItem(cube(4), mat, bad, "nan")
    with pytest.raises(CameraError, match="non-uniform scale"):
        MaterialItem(cube(4), mat, np.diag([1.0, 2.0, 1.0, 1.0]), "squashed")


def test_shadow_volumes_are_built_once_and_an_orbit_reuses_them(renderer):
    stack, mat, lighting = _smoke()
    settings = RenderSettings(width=8, height=8, step=1.0)
    first = render_material(renderer, [item(stack, mat)], lighting, Camera.orbit_volume(stack.grids["density"], 10, 5),
                            settings, "FAST")
    # 4 lights, the world, and the fire's glow on its own smoke
    assert not first.material["shadows"]["reused"] and first.material["shadows"]["volumes"] == 6
    builds = renderer.shadow_builds
    orbit = render_material(renderer, [item(stack, mat)], lighting, Camera.orbit_volume(stack.grids["density"], 80, 30),
                            settings.with_(step=2.0), "FAST")
    assert orbit.material["shadows"]["reused"] and renderer.shadow_builds == builds
    moved = Lighting((Light("SUN", (2, 2, 2), direction=(0.0, 0.0, -1.0)),), lighting.world)
    render_material(renderer, [item(stack, mat)], moved, Camera.orbit_volume(stack.grids["density"], 80, 30),
                    settings, "FAST")
    assert renderer.shadow_builds == builds + 3  # the sun, the world and the glow again: the light moved


@pytest.mark.parametrize("emits, world", [(False, True), (True, True), (True, False)],
                         ids=["occlusion", "occlusion-and-glow", "glow"])
def test_a_grey_extinction_keeps_its_lighting_volumes_in_one_colour(renderer, monkeypatch, emits, world):
    """Scattering coloured, extinction grey (Volume Scatter and Volume Absorption of one colour: their
    extinction is twice the density in every channel): the sun's shadow and the world's occlusion are stored
    as one colour and the kernel is built for one (a third of the reads and exps per sample); the image is
    the three colours' (GREY_TOLERANCE < 0 keeps three) and the float64 reference's; a coloured extinction
    keeps three."""
    from addon.core.render import material_scene

    stack, _, _ = _smoke()
    tint = const(0.8, 0.6, 0.4)
    closure = M.add_shader(M.volume_scatter(tint, op("MULTIPLY", const(2.0), Grid("density")), const(0.2)),
                           M.volume_absorption(tint, op("MULTIPLY", const(2.0), Grid("density"))))
    if emits:
        closure = M.add_shader(closure, M.emission(const(1.0, 0.4, 0.1), Grid("temperature")))
    mat = M.finish(closure)
    lighting = Lighting((Light("SUN", (2.0, 2.0, 2.0), direction=(-0.6, -0.3, -0.7)),),
                        World((0.3, 0.4, 0.5)) if world else World())
    cam = Camera.orbit_volume(stack.grids["density"], 35, 20)
    settings = RenderSettings(width=16, height=16, step=0.5)

    def render():
        renderer.__dict__.pop("_material", None)  # the shadow volumes built anew
        return render_material(renderer, [item(stack, mat)], lighting, cam, settings, "FAST")

    grey = render()
    assert grey.material["shadows"]["colours"] == 1
    assert "-DLIGHT_COLOURS=1" in grey.build_options
    monkeypatch.setattr(material_scene, "GREY_TOLERANCE", -1.0)
    three = render()
    assert three.material["shadows"]["colours"] == 3 and "-DLIGHT_COLOURS=3" in three.build_options
    assert grey.material["shadows"]["bytes"] < three.material["shadows"]["bytes"]
    peak = three.image[..., :3].max()
    assert peak > 0
    np.testing.assert_allclose(grey.image, three.image, atol=1e-5 * peak)
    np.testing.assert_allclose(grey.transmittance, three.transmittance, atol=1e-6)
    ref, _ = render_material_reference([item(stack, mat)], lighting, cam, settings, ert=True)
    np.testing.assert_allclose(grey.image[..., :3], ref[..., :3], atol=0.02 * peak)
    monkeypatch.undo()
    tinted = M.finish(M.add_shader(M.volume_scatter(tint, Grid("density"), const(0.2)),
                                   M.volume_absorption(const(0.5), Grid("density"))))
    renderer.__dict__.pop("_material", None)
    coloured = render_material(renderer, [item(stack, tinted)], lighting, cam, settings, "FAST")
    assert coloured.material["shadows"]["colours"] == 3


def test_editing_a_materials_numbers_reuses_its_kernels(renderer):
    """A material's numbers (its inputs' values, a ColorRamp's stops) are read from its table, not compiled
    into its code: a new Density, colour or stop builds no kernel (a slider dragged in the viewport renders
    at once; the fire's kernels took 2.5 s to build) and renders the new value, as the float64 reference has
    it; a material of another shape (one more node) builds anew."""
    from addon.core.look.expressions import Ramp

    stack, _, lighting = _smoke()
    cam = Camera.orbit_volume(stack.grids["density"], 35, 20)
    settings = RenderSettings(width=12, height=12, step=0.5)

    def material(density: float, stop: float, shape: bool = False):
        ramp = Ramp(Grid("temperature"), ((0.0, (0.0, 0.0, 0.0, 1.0)), (stop, (1.0, 0.5, 0.1, 1.0))))
        emit = op("MULTIPLY", ramp, const(3.0))
        return M.finish(M.add_shader(M.volume_scatter(const(0.9, 0.7, 0.5), op("MULTIPLY", const(density), Grid("density")),
                                                      const(0.3)),
                                     M.emission(op("ADD", emit, const(0.1)) if shape else emit, const(1.0))))

    first = render_material(renderer, [item(stack, material(2.0, 0.8))], lighting, cam, settings, "FAST")
    builds = renderer.programs.builds
    edited = material(3.5, 0.5)
    again = render_material(renderer, [item(stack, edited)], lighting, cam, settings, "FAST")
    assert renderer.programs.builds == builds
    assert again.material["code_hash"] == first.material["code_hash"]
    assert not np.allclose(again.image, first.image, atol=1e-3)
    ref, _ = render_material_reference([item(stack, edited)], lighting, cam, settings, ert=True)
    peak = ref[..., :3].max()
    assert np.abs(again.image[..., :3] - ref[..., :3]).max() <= 0.02 * peak
    other = render_material(renderer, [item(stack, material(3.5, 0.5, shape=True))], lighting, cam, settings, "FAST")
    assert renderer.programs.builds > builds and other.material["code_hash"] != first.material["code_hash"]


def test_several_volumes_shadow_each_other(renderer):
    """Two volumes in one frame: the ball's shadow falls on the other volume (shadows through every volume)."""
    n = 16
    z, y, x = np.mgrid[:n, :n, :n]
    ball = GridStack.single(Volume(((((x - 7.5) ** 2 + (y - 7.5) ** 2 + (z - 7.5) ** 2) < 30) * 5.0).astype(np.float32)))
    floor = GridStack.single(Volume(np.full((2, 24, 24), 0.2, np.float32)))
    mat = M.finish(M.volume_scatter(const(1, 1, 1), Grid("density"), const(0.0)))
    above = np.eye(4)
    above[:3, 3] = (-4.0, -4.0, -12.0)  # world -> the ball's frame: the ball sits 12 above the floor
    sun = Lighting((Light("SUN", (3, 3, 3), direction=(0, 0, -1)),))
    cam = Camera(position=(11.5, 11.5, -100.0), target=(11.5, 11.5, 0.5), up=(0, 1, 0), projection="orthographic",
                 ortho_height=12.0)  # from below, so only the floor is seen in front
    items = [MaterialItem(floor, mat, np.eye(4), "floor"), MaterialItem(ball, mat, above, "ball")]
    res = render_material(renderer, items, sun, cam, RenderSettings(width=12, height=12, step=0.5), "SCENE")
    ref, _ = render_material_reference(items, sun, cam, RenderSettings(width=12, height=12, step=0.5), ert=True)
    assert res.image[6, 6, 0] < 0.5 * res.image[1, 1, 0]
    np.testing.assert_allclose(res.image[..., :3], ref[..., :3], atol=0.03 * ref[..., :3].max())


# ---------------------------------------------------------------- grids
def test_sparse_channels_hold_the_dense_values(renderer):
    """The multi-channel atlas reads every grid's value at the same position, bricks stored where any varies."""
    n = 40
    rng = np.random.default_rng(1)
    a = np.zeros((n, n, n), np.float32)
    a[5:15, 5:15, 5:15] = rng.random((10, 10, 10))
    b = np.zeros((n, n, n), np.float32)
    b[20:30, 22:33, 2:9] = rng.random((10, 11, 7))       # varies where a is constant
    stack = GridStack({"a": from_dense(Volume(a)), "b": Volume(b)})
    dense, sparse = stack.to_channels("dense"), stack.to_channels("sparse")
    points = rng.random((4000, 3)) * (n - 1)
    np.testing.assert_array_equal(dense.sample(points), sparse.sample(points))
    assert 0 < sparse.stored_bricks < sparse.box_bricks


def test_a_grid_smaller_than_the_others_reads_zero_outside_its_box():
    n = 24
    big = Volume(np.ones((n, n, n), np.float32), name="density")
    small = Volume(np.full((8, 8, 8), 2.0, np.float32), origin=(8.0, 8.0, 8.0), name="flame")
    stack = GridStack({"density": big, "flame": small})
    for layout in ("dense", "sparse"):
        ch = stack.to_channels(layout)
        values = ch.values_at(np.array([10, 2, 20]), np.array([10, 2, 9]), np.array([10, 2, 9]))
        np.testing.assert_array_equal(values[1], [2.0, 0.0, 0.0])
        np.testing.assert_array_equal(values[0], [1.0, 1.0, 1.0])


def test_a_vector_grid_is_a_colour(renderer):
    """Principled Volume's Color Attribute reads a vector grid as a colour, per channel."""
    n = 8
    colour = {f"color.{c}": Volume(np.full((n, n, n), v, np.float32)) for c, v in zip("xyz", (0.2, 0.5, 1.0))}
    stack = GridStack({"density": Volume(np.ones((n, n, n), np.float32)), **colour}, vectors=("color",))
    mat = M.finish(M.principled_volume({"Density": const(0.5), "Color": const(1.0, 1.0, 1.0),
                                        "Density Attribute": "density", "Color Attribute": "color"}))
    assert mat.grids == {"density", "color"}
    res = render_material(renderer, [item(stack, mat)], Lighting(world=World((1.0, 1.0, 1.0))), down(n),
                          RenderSettings(width=8, height=8, step=0.25), "BVR")
    ref, _ = render_material_reference([item(stack, mat)], Lighting(world=World((1.0, 1.0, 1.0))), down(n),
                                       RenderSettings(width=8, height=8, step=0.25))
    rgb = res.image[4, 4, :3]
    assert rgb[0] < rgb[1] < rgb[2]
    # lit by the world alone: the ambient volume's 8 points across an optically thick cube cost 3%
    np.testing.assert_allclose(rgb, ref[4, 4, :3], rtol=0.05)


def test_memory_report_counts_each_grid(renderer):
    stack, mat, lighting = _smoke()
    res = render_material(renderer, [item(stack, mat, "fire")], lighting, down(32), RenderSettings(width=4, height=4),
                          "FAST")
    grids = res.storage["grids"]["fire"]
    # the blackbody of the temperature, as Cycles averages it per voxel (look/per_voxel.py): a colour grid
    assert set(grids) == {"density", *(f"temperature per voxel.{c}" for c in "xyz")}
    assert all(v > 0 for v in grids.values())
    assert res.material["channels"]["fire"] == ["density", *(f"temperature per voxel.{c}" for c in "xyz")]


# ---------------------------------------------------------------- what Cycles averages per voxel
def _checker_fire(layout: str = "dense"):
    """Temperature 0 and 2 (2000 K) in alternate x slices, a thin constant density: a flame's edge everywhere."""
    n = 8
    temp = np.zeros((n, n, n), np.float32)
    temp[:, :, ::2] = 2.0
    grids = {"density": Volume(np.full((n, n, n), 0.05, np.float32)), "temperature": Volume(temp)}
    if layout == "sparse":
        grids = {k: from_dense(v) for k, v in grids.items()}
    mat = M.finish(M.principled_volume({"Density": const(1.0), "Blackbody Intensity": const(1.0),
                                        "Density Attribute": "density", "Temperature Attribute": "temperature"}))
    return GridStack(grids), mat


@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_the_blackbody_is_blended_from_its_voxels_as_cycles_reads_the_temperature(renderer, layout):
    """Cycles reads Principled Volume's temperature one voxel at a time (a stochastic lookup), so between a
    2000 K and a cold voxel it shows the mean of their radiances, not the radiance of 1000 K: the term is a
    grid of its own, evaluated per voxel (look/per_voxel.py); the kernels and the reference agree on it."""
    from addon.core.look import per_voxel

    stack, mat = _checker_fire(layout)
    blended = item(stack, mat)
    assert blended.material.grids == {"density", "temperature per voxel"}
    from addon.core.look.expressions import evaluate

    # the radiance of one 2000 K voxel, from the unsplit expression
    radiance = evaluate(per_voxel.unmarked(mat).emission, {"temperature": np.full(1, 2.0), "density": np.full(1, 0.05)},
                        (1,))[0]
    channel = blended.grids.grids["temperature per voxel.x"]
    values = channel.to_dense().data if layout == "sparse" else channel.data
    np.testing.assert_allclose(values[:, :, ::2], radiance[0], rtol=1e-6)
    assert np.all(values[:, :, 1::2] == 0.0)
    camera, settings = down(8), RenderSettings(width=16, height=16, step=0.125)
    image = render_material(renderer, [blended], NONE, camera, settings, "BVR").image
    ref, _ = render_material_reference([blended], NONE, camera, settings)
    np.testing.assert_allclose(image[..., :3], ref[..., :3], rtol=5e-3, atol=1e-7)  # float32 steps against float64
    # against the blackbody of the blended temperature (what a renderer without stochastic reads shows)
    at_sample = MaterialItem(stack, per_voxel.unmarked(mat), np.eye(4), "v")
    plain = render_material(renderer, [at_sample], NONE, camera, settings, "BVR").image
    ratio = image[..., 0].mean() / plain[..., 0].mean()
    assert 2.0 < ratio < 3.2, ratio  # T^4 over a linear ramp: 1/2 against 1/5 of the hot radiance


def test_a_per_voxel_term_of_two_grids_stays_at_the_sample_with_a_note():
    from addon.core.look.per_voxel import split_per_voxel

    stack, _ = _checker_fire()
    stack = GridStack({**stack.grids, "heat": stack.grids["temperature"]})
    mat = M.finish(M.principled_volume({"Density": const(1.0), "Blackbody Intensity": Grid("heat"),
                                        "Density Attribute": "density", "Temperature Attribute": "temperature"}))
    split, grids = split_per_voxel(mat, stack)
    assert split.grids == {"density", "temperature", "heat"} and set(grids.grids) == set(stack.grids)
    assert any("averages per voxel is evaluated at the sample" in note for note in split.notes), split.notes


# ---------------------------------------------------------------- numerical stability
def test_stiff_and_extreme_coefficients_stay_finite(renderer):
    """Density of 1e6 (opaque in a voxel), 1e-9 (no float32 attenuation at all) and emission of 1e20:
    finite, the closed form's limits, no NaN."""
    n = 8
    for density, emit in ((1e6, 1.0), (1e-9, 1.0), (0.5, 1e20), (0.0, 3.0)):
        mat = M.finish(M.add_shader(M.emission(const(1, 1, 1), op("MULTIPLY", const(emit), Grid("density"))),
                                    M.volume_absorption(const(0, 0, 0), op("MULTIPLY", const(density), Grid("density")))))
        res = render_material(renderer, [item(cube(n), mat)], NONE, down(n), S, "BVR")
        assert np.isfinite(res.image).all() and np.isfinite(res.transmittance).all()
        v = res.image[8, 8, 0]
        expected = emit * (n if density == 0 else -math.expm1(-density * n) / density)
        assert v == pytest.approx(expected, rel=1e-3)


def test_nan_voxels_are_transparent_and_dark(renderer):
    n = 8
    d = np.ones((n, n, n), np.float32)
    d[:, :, :4] = np.nan
    mat = M.finish(M.add_shader(M.emission(const(1, 1, 1), Grid("density")),
                                M.volume_absorption(const(0, 0, 0), Grid("density"))))
    res = render_material(renderer, [item(GridStack.single(Volume(d)), mat)], NONE, down(n), S, "FAST")
    assert np.isfinite(res.image).all()


# ---------------------------------------------------------------- the generated code and the bounds
def _expressions():
    """One tree per operation the translation produces, on a grid g (and h) spanning negative and positive."""
    from addon.core.look import expressions as ex

    g, h = Grid("g"), Grid("h")
    trees = {}
    for name in sorted(ex.UNARY):
        trees[name] = op(name, g)
    for name in sorted(ex.BINARY):
        trees[name] = op(name, g, h)
    for name in sorted(ex.TERNARY):
        trees[name] = op(name, g, h, const(0.7))
    trees["CLAMPED"] = op("MULTIPLY", g, h, clamp=True)
    for mode in ex.MAP_RANGE_MODES:
        trees[f"MAP_RANGE_{mode}"] = ex.map_range(g, const(-1.0), const(2.0), const(0.5), const(-3.0), mode=mode,
                                                  steps=const(3.0), clamp=True)
    stops = ((0.1, (0.2, 0.4, 0.8, 0.5)), (0.5, (1.0, 0.0, 0.3, 1.0)), (0.8, (0.0, 1.0, 0.5, 0.2)))
    for interpolation in ("LINEAR", "CONSTANT", "EASE"):
        trees[f"RAMP_{interpolation}"] = ex.Ramp(op("MULTIPLY", g, const(0.25)), stops, interpolation, "color")
    trees["RAMP_ALPHA"] = ex.Ramp(g, stops, "LINEAR", "alpha")
    trees["BLACKBODY"] = ex.Op("BLACKBODY", (op("MULTIPLY", op("ABSOLUTE", g), const(3000.0)),), 3)
    trees["LUMINANCE"] = ex.luminance(ex.Op("COMBINE", (g, h, op("MULTIPLY", g, h)), 3))
    return trees


@pytest.mark.parametrize("name", sorted(_expressions()))
def test_every_operation_compiles_to_what_numpy_computes(renderer, name):
    """Emission = the tree of two grids, constant along z, seen along z: the kernel's generated code against
    the float64 reference, which evaluates the same tree with expressions.evaluate (numpy), sample by sample."""
    from addon.core.look import expressions as ex

    n = 16
    yy, xx = np.mgrid[:n, :n].astype(np.float32)
    g2 = (xx - 6.3) * 0.4 + 0.01 * yy           # -2.5 .. 3.6 across the image
    h2 = (yy - 7.1) * 0.35 + 0.02 * xx + 0.05
    stack = GridStack({"g": Volume(np.repeat(g2[None], n, axis=0)), "h": Volume(np.repeat(h2[None], n, axis=0))})
    tree = _expressions()[name]
    mat = M.VolumeMaterial(scatter=const(0.0, 0.0, 0.0), absorb=const(0.0, 0.0, 0.0),
                           emission=ex.as_color(tree), name=name)
    cam = Camera(position=(7.5, 7.5, 200.0), target=(7.5, 7.5, 7.5), up=(0, 1, 0), projection="orthographic",
                 ortho_height=16.0)
    settings = RenderSettings(width=n, height=n, step=0.5)
    res = render_material(renderer, [item(stack, mat)], NONE, cam, settings, "BVR")
    ref, _ = render_material_reference([item(stack, mat)], NONE, cam, settings)
    scale = max(1.0, np.abs(ref[..., :3]).max())
    close = np.isclose(res.image[..., :3], ref[..., :3], rtol=3e-5, atol=3e-5 * scale)
    # where a function jumps, a sample that lands on the jump may fall on either side in float32
    jumps = name in ("ROUND", "FLOOR", "CEIL", "TRUNC", "FRACT", "MODULO", "FLOORED_MODULO", "SNAP", "WRAP",
                     "PINGPONG", "SIGN", "LESS_THAN", "GREATER_THAN", "COMPARE", "MAP_RANGE_STEPPED", "RAMP_CONSTANT")
    assert close.mean() >= (0.99 if jumps else 1.0), f"{name}: {np.count_nonzero(~close)} values differ"
    assert np.abs(ref[..., :3]).max() > 0


def test_bounds_hold_every_value_in_the_box():
    """The interval arithmetic behind empty space skipping never leaves a value out: random boxes of (g, h),
    random points in them, every tree."""
    from addon.core.look import expressions as ex

    rng = np.random.default_rng(7)
    count = 300
    lo_g, lo_h = rng.uniform(-3, 3, count), rng.uniform(-3, 3, count)
    hi_g, hi_h = lo_g + rng.uniform(0, 2, count), lo_h + rng.uniform(0, 2, count)
    ranges = {"g": (lo_g, hi_g), "h": (lo_h, hi_h)}
    for name, tree in _expressions().items():
        lo, hi = ex.bounds(tree, ranges, count)
        for _ in range(20):
            t = rng.random((2, count))
            grids = {"g": lo_g + t[0] * (hi_g - lo_g), "h": lo_h + t[1] * (hi_h - lo_h)}
            v = ex.evaluate(tree, grids, (count,))
            ok = np.isnan(v) | ((v >= lo - 1e-9 * np.abs(lo)) & (v <= hi + 1e-9 * np.abs(hi)))
            assert ok.all(), f"{name}: a value outside its bounds"


def test_a_brick_is_empty_only_where_extinction_and_emission_are_zero(renderer):
    from addon.core.render.material_scene import visibility

    n = 32
    d = np.zeros((n, n, n), np.float32)
    d[:8, :8, :8] = 1.0
    stack = GridStack.single(Volume(d))
    dense = M.finish(M.volume_absorption(const(0, 0, 0), Grid("density")))
    seen = visibility(item(stack, dense), stack.to_channels("dense"), 8)
    assert seen[0, 0, 0] and seen[1, 1, 1] and not seen[3, 3, 3]  # bricks padded by the voxel a read reaches
    glow = M.finish(M.add_shader(M.emission(const(1, 1, 1), const(1.0)), M.volume_absorption(const(0, 0, 0),
                                                                                          Grid("density"))))
    assert visibility(item(stack, glow), stack.to_channels("dense"), 8).all()  # emission fills the box
