"""Image error metrics against hand-computed values."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from addon.core.measure.metrics import error_report, image_error, json_safe


def test_identical_images_have_infinite_psnr():
    img = np.random.default_rng(0).random((3, 4, 4))
    err = image_error(img, img.copy())
    assert err["rmse"] == 0.0 and err["max_abs_error"] == 0.0 and err["psnr_db"] == float("inf")
    assert json_safe(err)["psnr_db"] is None
    json.dumps(json_safe(err), allow_nan=False)


def test_hand_computed_errors():
    # 1 x 2 x 4: the only differences are 0.1 and -0.3 among 8 values.
    ref = np.zeros((1, 2, 4))
    img = ref.copy()
    img[0, 0, 1] = 0.1
    img[0, 1, 3] = -0.3
    err = image_error(img, ref)
    rmse = math.sqrt((0.01 + 0.09) / 8)
    assert err["rmse"] == pytest.approx(rmse, rel=1e-15)
    assert err["max_abs_error"] == pytest.approx(0.3, rel=1e-15)
    assert err["psnr_db"] == pytest.approx(-20 * math.log10(rmse), rel=1e-15)
    assert err["max_error_pixel"] == [0, 1]
    assert err["nonfinite"] == 0


def test_float32_image_is_measured_in_float64():
    ref = np.full((2, 2, 4), 0.1)
    img = ref.astype(np.float32)
    err = error_report(img, ref)
    assert 0 < err.max_abs_error < 1e-8  # the float32 rounding of 0.1, not lost in a float32 subtraction


def test_nan_in_the_image_is_never_accurate():
    ref = np.zeros((2, 2, 4))
    img = ref.copy()
    img[1, 1, 2] = np.nan
    err = image_error(img, ref)
    assert err["nonfinite"] == 1 and math.isnan(err["rmse"]) and math.isnan(err["psnr_db"])
    safe = json_safe(err)
    assert safe["rmse"] is None and safe["max_abs_error"] is None
    json.dumps(safe, allow_nan=False)


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        image_error(np.zeros((2, 2, 4)), np.zeros((2, 3, 4)))


def test_json_safe_nested_and_numpy():
    out = json_safe({"a": [np.float32(1.5), float("-inf")], "b": (np.int64(3), {"c": float("nan")}), "d": "x"})
    assert out == {"a": [1.5, None], "b": [3, {"c": None}], "d": "x"}
    assert type(out["b"][0]) is int
