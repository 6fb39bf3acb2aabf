"""The float64 reference renderer against hand-computed results of docs/model.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

from addon.core.errors import SettingsError, TransferFunctionError
from addon.core.look.transfer import TransferFunction, preset
from addon.core.render.camera import Camera
from addon.core.render.reference import clip_rays, render_reference
from addon.core.render.settings import RenderSettings
from addon.core.volumes.phantoms import single_voxel, thin_shell
from addon.core.volumes.volume import Volume


def top_down(volume: Volume, height: float) -> Camera:
    """Orthographic camera looking down -z at the volume, x to the right and y up in the image."""
    cx, cy, _ = volume.center
    return Camera(position=(cx, cy, 50.0), target=(cx, cy, 0.0), up=(0.0, 1.0, 0.0),
                  projection="orthographic", ortho_height=height)


def render(volume, tf, camera, width=8, height=8, ert=False, **kw):
    settings = RenderSettings(width=width, height=height, **kw)
    table = tf.step_table(volume.value_range, settings.step / tf.unit_step)
    return render_reference(volume, table, camera.basis(width, height), settings, ert=ert)


def test_single_voxel_matches_hand_computation():
    # 5^3 zeros with voxel (2, 2, 2) = 1 after normalisation.  The ray of pixel (2, 2) runs down x = y = 2
    # from z = 4.5; step 0.5 puts midpoints at z = 4.25, 3.75, ..., -0.25 (N = ceil(5 / 0.5 - 1/2) = 10).
    # Trilinear along z is the hat 1 - |z - 2|: nonzero samples at z = 2.75, 2.25, 1.75, 1.25 with
    # s = 0.25, 0.75, 0.75, 0.25.  Central differences at z +- 1 give g_z = (S(z+1) - S(z-1)) / 2 =
    # -0.375, -0.125, +0.125, +0.375 (g_x = g_y = 0), so c = 1 and lit = 0.5 (0.3 + 0.7) + 0.2 = 0.7.
    vol = single_voxel(5)
    tf = TransferFunction(points=((0.0, 0, 0, 0, 0), (0.2, 0.5, 0.5, 0.5, 0.5), (1.0, 0.5, 0.5, 0.5, 0.5)))
    res = render(vol, tf, top_down(vol, 5.0), width=5, height=5, step=0.5)
    tau = float(np.float32(-math.log1p(-0.5) * 0.5))  # the table is float32
    a = -math.expm1(-tau)
    colour = 0.0
    for k, g in enumerate((-0.375, -0.125, 0.125, 0.375)):
        m = g * g / (g * g + 1e-6)
        shaded = (1 - m) * 0.5 + m * 0.7
        colour += math.exp(-k * tau) * a * shaded
    expected = [colour, colour, colour, -math.expm1(-4 * tau)]  # alpha = 1 - (1 - 0.5)^2 = 0.75
    assert res.image[2, 2] == pytest.approx(expected, abs=1e-12)
    assert expected[3] == pytest.approx(0.75, abs=1e-6)
    others = res.image.copy()
    others[2, 2] = 0
    assert np.abs(others).max() < 1e-12
    assert (res.samples_per_pixel == 10).all() and res.samples_taken == 250 and res.rays_with_samples == 25


def test_empty_volume_gives_zeros():
    vol = Volume(np.zeros((6, 7, 8), dtype=np.uint8))
    res = render(vol, preset("grayscale"), Camera.orbit_volume(vol), step=0.7)
    assert res.samples_taken > 0
    assert (res.image == 0).all()


def test_constant_volume_alpha_is_exact():
    # A constant volume normalises to 0; a one-point TF gives the same tau everywhere and no gradient,
    # so each pixel is (rgb alpha, alpha) with alpha = 1 - exp(-tau N) for its own sample count N.
    vol = Volume(np.full((5, 5, 5), 7.0, dtype=np.float32))
    tf = TransferFunction(points=((0.0, 0.3, 0.6, 0.9, 0.2),))
    res = render(vol, tf, Camera.orbit_volume(vol, 25, 35), width=16, height=12, step=0.3)
    tau = float(np.float32(-math.log1p(-0.2) * 0.3))
    alpha = -np.expm1(-tau * res.samples_per_pixel)
    np.testing.assert_allclose(res.image[..., 3], alpha, rtol=1e-13, atol=0)
    rgb = np.float32([0.3, 0.6, 0.9]).astype(np.float64)  # the table stores float32 colours
    np.testing.assert_allclose(res.image[..., :3], alpha[..., None] * rgb, rtol=1e-12, atol=1e-15)
    assert res.samples_per_pixel.max() > 10
    # Straight down the z axis the box is 5 long: midpoints 0.15 .. 4.95, N = ceil(5 / 0.3 - 1/2) = 17.
    axis = render(vol, tf, top_down(vol, 4.0), width=4, height=4, step=0.3)
    assert (axis.samples_per_pixel == 17).all()
    assert axis.image[..., 3] == pytest.approx(np.full((4, 4), -math.expm1(-17 * tau)), rel=1e-13)


def test_nan_voxels_never_give_nan_pixels():
    rng = np.random.default_rng(3)
    data = rng.random((12, 10, 9)).astype(np.float32)
    data[rng.random(data.shape) < 0.15] = np.nan
    data[0, 0, 0] = np.inf
    vol = Volume(data, spacing=(1.0, 0.7, 1.3))
    res = render(vol, preset("grayscale"), Camera.orbit_volume(vol), width=20, height=20, step=0.4)
    assert np.isfinite(res.image).all()
    assert 0 < res.samples_shaded < res.samples_taken
    assert res.image[..., 3].max() > 0.1


def test_all_nan_volume_is_transparent():
    vol = Volume(np.full((4, 4, 4), np.nan, dtype=np.float32))
    res = render(vol, TransferFunction(points=((0.0, 1, 1, 1, 0.9),)), Camera.orbit_volume(vol))
    assert (res.image == 0).all() and res.samples_shaded == 0 and res.samples_taken > 0


def smooth_blob() -> Volume:
    g = (np.arange(32) - 15.5) / 8.0
    data = np.exp(-(g[None, None, :] ** 2 + g[None, :, None] ** 2 + g[:, None, None] ** 2))
    return Volume(data.astype(np.float32), value_range=(0.0, 1.0))


def test_halving_the_step_changes_little():
    # Opacity correction makes the image independent of the step up to the integration error, which
    # is first order here (the last partial step before the box exit is not sampled): measured max
    # |diff| 0.0043 (1 -> 0.5), 0.0021 (0.5 -> 0.25), 0.0011 (0.25 -> 0.125) on this blob.
    vol = smooth_blob()
    tf, cam = preset("grayscale"), Camera.orbit_volume(vol)
    half, quarter = (render(vol, tf, cam, width=32, height=32, step=s).image for s in (0.5, 0.25))
    assert np.abs(half - quarter).max() < 0.004
    # Without the correction (the 0.5 table used at step 0.25) the image changes a hundred times more.
    settings = RenderSettings(width=32, height=32, step=0.25)
    wrong = render_reference(vol, tf.step_table(vol.value_range, 0.5), cam.basis(32, 32), settings).image
    assert np.abs(wrong - half).max() > 0.2


def test_halving_the_step_on_a_thin_shell():
    # Sharp structure: silhouette pixels move most (measured max 0.118, RMSE 0.0071 at 48 x 48).
    vol = thin_shell(64)
    tf, cam = preset("grayscale"), Camera.orbit_volume(vol)
    half, quarter = (render(vol, tf, cam, width=48, height=48, step=s).image for s in (0.5, 0.25))
    assert np.sqrt(np.mean((half - quarter) ** 2)) < 0.012
    assert np.abs(half - quarter).max() < 0.2


def test_camera_inside_the_volume():
    vol = Volume(np.full((9, 9, 9), 3, dtype=np.uint8))
    tf = TransferFunction(points=((0.0, 1, 1, 1, 0.1),))
    cam = Camera(position=(4.0, 4.0, 4.0), target=(9.0, 4.0, 4.0), fov_deg=60.0)
    res = render(vol, tf, cam, width=5, height=5, step=0.5)
    assert res.rays_with_samples == 25
    # The central ray starts at t = 0 and leaves through x = 8.5: t1 = 4.5, N = ceil(9 - 1/2) = 9.
    assert res.samples_per_pixel[2, 2] == 9
    tau = float(np.float32(-math.log1p(-0.1) * 0.5))
    assert res.image[2, 2, 3] == pytest.approx(-math.expm1(-9 * tau), rel=1e-13)


def test_row_zero_is_the_top():
    data = np.zeros((4, 8, 8), dtype=np.uint8)
    data[:, 4:, :] = 200  # large y: the top of an image whose up is +y
    vol = Volume(data)
    res = render(vol, preset("grayscale"), top_down(vol, 8.0), step=0.5)
    assert (res.image[:4, :, 3] > 0.1).all() and (res.image[4:, :, 3] == 0).all()


def test_ert_stops_rays_and_bounds_the_change():
    vol = thin_shell(32, thickness=4.0)
    tf = TransferFunction(points=((0.0, 0, 0, 0, 0), (0.3, 1, 0.8, 0.6, 0.9), (1.0, 1, 0.8, 0.6, 0.9)))
    cam = Camera.orbit_volume(vol)
    bvr = render(vol, tf, cam, width=24, height=24, step=0.5)
    ert = render(vol, tf, cam, width=24, height=24, step=0.5, ert=True, ert_threshold=0.9)
    assert ert.rays_terminated > 0 and ert.samples_taken < bvr.samples_taken
    stopped = ert.samples_per_pixel < bvr.samples_per_pixel
    assert stopped.sum() == ert.rays_terminated
    assert (ert.image[stopped][:, 3] > 0.9).all()
    np.testing.assert_array_equal(ert.image[~stopped], bvr.image[~stopped])
    # What ERT drops is at most the light left, T < 0.1, times the brightest shaded colour (1 + 0.2).
    assert np.abs(ert.image - bvr.image).max() < 0.1 * 1.2
    never = render(vol, tf, cam, width=24, height=24, step=0.5, ert=True, ert_threshold=1.0)
    assert never.rays_terminated == 0 and np.array_equal(never.image, bvr.image)


def test_too_many_steps_is_refused():
    vol = Volume(np.zeros((8, 8, 8), dtype=np.uint8))
    with pytest.raises(SettingsError, match="max_steps"):
        render(vol, preset("grayscale"), Camera.orbit_volume(vol), step=0.5, max_steps=10)


def test_rays_that_miss_are_background():
    vol = Volume(np.ones((4, 4, 4), dtype=np.uint8))
    away = Camera(position=(10.0, 10.0, 10.0), target=(20.0, 20.0, 20.0))
    res = render(vol, TransferFunction(points=((0.0, 1, 1, 1, 1),)), away)
    assert res.rays_with_samples == 0 and res.samples_taken == 0 and (res.image == 0).all()


def test_axis_parallel_rays_on_the_box_face():
    origins = np.array([[0.5, 0.0, -5.0], [0.6, 0.0, -5.0], [0.0, 0.0, 0.0]])
    dirs = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    t0, t1 = clip_rays(origins, dirs, (-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))
    assert (t0[0], t1[0]) == (4.5, 5.5)  # on the face x = 0.5: inside, ends included
    assert t1[1] <= t0[1]  # beside the box
    assert (t0[2], t1[2]) == (0.0, 0.5)  # from the centre


def test_bad_table_is_refused():
    vol = Volume(np.zeros((2, 2, 2)))
    cam = Camera.orbit_volume(vol)
    with pytest.raises(TransferFunctionError):
        render_reference(vol, np.zeros((10, 3)), cam.basis(2, 2), RenderSettings(width=2, height=2))


def scalar_pixel(vol: Volume, lut: np.ndarray, origin, direction, settings: RenderSettings):
    """One ray by the model, sample by sample in plain Python floats: checks the vectorised marcher."""
    v = vol.normalized().astype(np.float64)
    nz, ny, nx = v.shape
    sp, org, h = vol.spacing, vol.origin, vol.min_spacing
    lo, hi = vol.box_min, vol.box_max
    t_near, t_far = -math.inf, math.inf
    for a in range(3):
        if direction[a] == 0:
            if not lo[a] <= origin[a] <= hi[a]:
                return np.zeros(4)
            continue
        ta, tb = (lo[a] - origin[a]) / direction[a], (hi[a] - origin[a]) / direction[a]
        t_near, t_far = max(t_near, min(ta, tb)), min(t_far, max(ta, tb))
    t0, dt = max(t_near, 0.0), settings.step * h
    if t_far <= t0:
        return np.zeros(4)

    def sample(x, y, z):
        out = 0.0
        c = [min(max(q, 0.0), m - 1.0) for q, m in zip((x, y, z), (nx, ny, nz), strict=True)]
        b = [math.floor(q) for q in c]
        for dz in (0, 1):
            for dy in (0, 1):
                for dx in (0, 1):
                    w = 1.0
                    for q, bq, dq in zip(c, b, (dx, dy, dz), strict=True):
                        w *= (q - bq) if dq else 1.0 - (q - bq)
                    corner = zip(b[::-1], (dz, dy, dx), (nz, ny, nx), strict=True)
                    zz, yy, xx = (min(bq + dq, m - 1) for bq, dq, m in corner)
                    out += w * v[zz, yy, xx]
        return out

    colour, depth, sh = np.zeros(3), 0.0, settings.shading
    for i in range(max(0, math.ceil((t_far - t0) / dt - 0.5))):
        t = t0 + (i + 0.5) * dt
        p = [(origin[a] + t * direction[a] - org[a]) / sp[a] for a in range(3)]
        s = sample(*p)
        if math.isnan(s):
            continue
        f = s * (len(lut) - 1)
        k = min(math.floor(f), len(lut) - 2)
        e = (1 - (f - k)) * lut[k] + (f - k) * lut[k + 1]
        g = []
        for a in range(3):
            up, dn = list(p), list(p)
            up[a] += 1.0
            dn[a] -= 1.0
            g.append((sample(*up) - sample(*dn)) / (2 * sp[a]) * h)
        if any(math.isnan(x) for x in g):
            g = [0.0, 0.0, 0.0]
        g2 = sum(x * x for x in g)
        c = abs(sum(-x * d for x, d in zip(g, direction, strict=True))) / math.sqrt(g2) if g2 > 0 else 0.0
        lit = e[:3] * (sh.ambient + sh.diffuse * c) + sh.specular * c ** sh.shininess
        m = g2 / (g2 + sh.gradient_epsilon ** 2)
        colour += math.exp(-depth) * -math.expm1(-e[3]) * ((1 - m) * e[:3] + m * lit)
        depth += e[3]
    return np.array([*colour, -math.expm1(-depth)])


def test_vectorised_marcher_agrees_with_a_scalar_loop():
    rng = np.random.default_rng(5)
    data = rng.integers(0, 1000, (7, 6, 9)).astype(np.float32)
    data[rng.random(data.shape) < 0.05] = np.nan
    vol = Volume(data, spacing=(1.0, 1.5, 0.8), origin=(2.0, -1.0, 0.5))
    tf = preset("mr")
    settings = RenderSettings(width=9, height=7, step=0.45)
    lut = tf.step_table(vol.value_range, settings.step).astype(np.float64)
    basis = Camera.orbit_volume(vol, 40, 25, fov_deg=40).basis(9, 7)
    res = render_reference(vol, lut, basis, settings)
    origins, dirs = basis.rays()
    for py, px in [(0, 0), (3, 4), (2, 6), (5, 2), (6, 8), (1, 1)]:
        expected = scalar_pixel(vol, lut, origins[py, px], dirs[py, px], settings)
        np.testing.assert_allclose(res.image[py, px], expected, rtol=1e-11, atol=1e-14)
    assert res.image[..., 3].max() > 0.2
