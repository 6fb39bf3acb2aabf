"""Intel's CPU OpenCL runtime beside PoCL (``addon/core/opencl/intel_cpu.py``) and the measured defaults.

The path logic runs everywhere on a fake environment prefix; the renders through Intel's device
run where ``requirements-intel.txt`` is installed (``.venv-bench``) and are skipped elsewhere.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.core.opencl import intel_cpu
from addon.core.opencl.devices import import_pyopencl, preferred_cpu, preferred_lanes

ROOT = Path(__file__).resolve().parents[1]


def _fake_prefix(tmp_path: Path, *names: str) -> Path:
    lib = tmp_path / "env" / "lib"
    lib.mkdir(parents=True)
    for name in names:
        (lib / name).write_bytes(b"not a real library")
    return tmp_path / "env"


def _tree(path: Path) -> set[str]:
    return {str(p.relative_to(path)) for p in path.rglob("*")}


def test_finds_the_runtime_library_in_a_prefix(tmp_path):
    prefix = _fake_prefix(tmp_path, "libintelocl.so.2026.22.10.0", "libintelocl.so-gdb.py", "libtbb.so.12")
    assert intel_cpu.find_runtime(prefix) == prefix / "lib" / "libintelocl.so.2026.22.10.0"
    (prefix / "lib" / "libintelocl.so").write_bytes(b"")
    assert intel_cpu.find_runtime(prefix) == prefix / "lib" / "libintelocl.so"  # the name the wheel promises


def test_adds_the_library_for_the_icd_loader_and_writes_nothing(tmp_path):
    prefix = _fake_prefix(tmp_path, "libintelocl.so")
    before = _tree(tmp_path)
    env: dict[str, str] = {}
    status = intel_cpu.enable(prefix, env, check_load=False)
    assert status.enabled and status.library == str(prefix / "lib" / "libintelocl.so")
    assert env == {"OCL_ICD_FILENAMES": str(prefix / "lib" / "libintelocl.so")}
    # OCL_ICD_VENDORS would replace /etc/OpenCL/vendors (the user's GPU drivers): never set
    assert "OCL_ICD_VENDORS" not in env
    assert _tree(tmp_path) == before  # no ICD file, nothing in the venv
    again = intel_cpu.enable(prefix, env, check_load=False)  # a second call adds nothing
    assert again.enabled and env["OCL_ICD_FILENAMES"] == str(prefix / "lib" / "libintelocl.so")


def test_nothing_changes_without_the_runtime(tmp_path, caplog):
    prefix = _fake_prefix(tmp_path, "libtbb.so.12")
    before = _tree(tmp_path)
    env = {"OCL_ICD_VENDORS": "/somewhere"}
    with caplog.at_level(logging.INFO, logger=intel_cpu.__name__):
        status = intel_cpu.enable(prefix, env)
    assert not status.enabled and status.library is None and "not installed" in status.how
    assert env == {"OCL_ICD_VENDORS": "/somewhere"}
    assert _tree(tmp_path) == before
    assert not [r for r in caplog.records if r.levelno >= logging.INFO]  # silently "not available"
    assert intel_cpu.enable(tmp_path / "no-such-env", {}).library is None


def test_the_users_icd_settings_are_kept_and_joined(tmp_path):
    prefix = _fake_prefix(tmp_path, "libintelocl.so")
    vendors = tmp_path / "vendors"
    vendors.mkdir()
    (vendors / "nvidia.icd").write_text("libnvidia-opencl.so.1\n")
    env = {"OCL_ICD_VENDORS": str(vendors), "OCL_ICD_FILENAMES": "/opt/other/libother.so"}
    status = intel_cpu.enable(prefix, env, check_load=False)
    assert status.enabled
    assert env["OCL_ICD_VENDORS"] == str(vendors)
    assert env["OCL_ICD_FILENAMES"] == os.pathsep.join(["/opt/other/libother.so", str(prefix / "lib" / "libintelocl.so")])
    assert any("kept" in note for note in status.notes)


def test_a_runtime_the_loader_already_lists_is_not_added_twice(tmp_path):
    prefix = _fake_prefix(tmp_path, "libintelocl.so")
    vendors = tmp_path / "vendors"
    vendors.mkdir()
    # the PyPI wheel's own ICD file names a placeholder path: it does not count
    (vendors / "intel-cpu.icd").write_text("/opt/anaconda1anaconda2anaconda3/lib/libintelocl.so\n")
    env = {"OCL_ICD_VENDORS": str(vendors)}
    assert intel_cpu.enable(prefix, env, check_load=False).how.endswith("added to OCL_ICD_FILENAMES")
    system = tmp_path / "system-intel" / "libintelocl.so"
    system.parent.mkdir()
    system.write_bytes(b"")
    (vendors / "intel-cpu.icd").write_text(f"{system}\n")
    env = {"OCL_ICD_VENDORS": str(vendors)}
    status = intel_cpu.enable(prefix, env, check_load=False)
    assert status.enabled and status.how.startswith("already listed") and "OCL_ICD_FILENAMES" not in env


def test_a_library_that_does_not_load_is_logged_and_left_out(tmp_path, caplog):
    prefix = _fake_prefix(tmp_path, "libintelocl.so")  # not an ELF file: dlopen fails
    env: dict[str, str] = {}
    with caplog.at_level(logging.WARNING, logger=intel_cpu.__name__):
        status = intel_cpu.enable(prefix, env)
    assert not status.enabled and "does not load" in status.how
    assert env == {}
    assert any("does not load" in r.getMessage() for r in caplog.records)


# ------------------------------------------------------------------ measured defaults

MEASURED = {"source": "bench/drivers.py", "machine": "test CPU, 2 logical cores", "date": "2026-01-01",
            "order": ["Intel(R) OpenCL", "Portable Computing Language"],
            "drivers": {"Intel(R) OpenCL": {"lanes": 8, "geomean_s": {"1": 0.30, "8": 0.20},
                                            "fast_s": {"1": 0.131, "8": 0.058}},
                        "Portable Computing Language": {"lanes": 8, "geomean_s": {"1": 0.60, "8": 0.25},
                                                        "fast_s": {"1": 0.217, "8": 0.071}}}}


class _Platform:
    def __init__(self, name: str) -> None:
        self.name = name


class _Device:
    def __init__(self, platform: str, kind: int) -> None:
        self.platform, self.type, self.name = _Platform(platform), kind, f"cpu on {platform}"


def test_lanes_follow_the_measurement_with_its_numbers():
    cl = import_pyopencl()
    cpu = int(cl.device_type.CPU)
    lanes, reason = preferred_lanes(_Device("Intel(R) OpenCL", cpu), MEASURED)
    assert lanes == 8
    assert "0.200 s" in reason and "1 lane 0.300 s" in reason and "0.058 s vs 0.131 s" in reason
    assert "bench/drivers.py" in reason
    one = {**MEASURED, "drivers": {"Intel(R) OpenCL": {**MEASURED["drivers"]["Intel(R) OpenCL"], "lanes": 1}}}
    assert preferred_lanes(_Device("Intel(R) OpenCL", cpu), one).lanes == 1
    assert preferred_lanes(_Device("Some CPU driver", cpu), MEASURED) == (8, preferred_lanes(
        _Device("Some CPU driver", cpu), {}).reason)
    assert "not measured" in preferred_lanes(_Device("Some CPU driver", cpu), MEASURED).reason
    assert preferred_lanes(_Device("NVIDIA CUDA", int(cl.device_type.GPU)), MEASURED).lanes == 1


def test_the_default_cpu_is_the_driver_measured_fastest():
    pocl, intel = _Device("Portable Computing Language", 2), _Device("Intel(R) OpenCL", 2)
    device, why = preferred_cpu([pocl, intel], MEASURED)
    assert device is intel and "0.200 s" in why and "Portable Computing Language 0.250 s" in why
    assert preferred_cpu([pocl], MEASURED) == (pocl, "")  # one CPU: no choice, nothing to explain
    device, why = preferred_cpu([pocl, intel], {})
    assert device is pocl and "no CPU driver" in why  # the listed order, without numbers


def test_the_committed_measurement_is_readable():
    from addon.core.opencl.devices import MEASURED_PATH, measured_cpu_drivers
    from addon.core.render.renderer import LANE_COUNTS

    if not MEASURED_PATH.exists():
        pytest.skip("no cpu_drivers.json committed")
    data = measured_cpu_drivers()
    assert data["order"] and all(d["lanes"] in LANE_COUNTS for d in data["drivers"].values())


# ------------------------------------------------------------------ the real runtime (.venv-bench)

needs_intel = pytest.mark.skipif(intel_cpu.find_runtime() is None,
                                 reason="Intel's CPU OpenCL runtime is not installed here (pip install -r "
                                        "requirements-intel.txt; .venv-bench has it)")


@needs_intel
def test_a_fresh_process_lists_intel_beside_pocl():
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OCL_ICD", "LD_LIBRARY_PATH"))}
    code = ("from addon.core.opencl.devices import import_pyopencl; cl = import_pyopencl(); "
            "print('|'.join(p.name for p in cl.get_platforms()))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
                         check=False)
    assert out.returncode == 0, out.stderr
    names = out.stdout.strip().splitlines()[-1].split("|")
    assert "Intel(R) OpenCL" in names and "Portable Computing Language" in names


def _cpu_on(cl, platform_name: str):
    for platform in cl.get_platforms():
        if platform.name.strip() == platform_name:
            return platform.get_devices(device_type=cl.device_type.CPU)[0]
    pytest.fail(f"{platform_name} is not listed; Intel runtime: {intel_cpu.STATUS.how}")


@needs_intel
@pytest.mark.parametrize("phantom", ["engine_like", "abdomen_like", "marschner_lobb"])  # uchar, short, float
def test_every_variant_renders_the_same_on_intel_and_pocl(phantom):
    from addon.core.look.first_look import preset_for
    from addon.core.render.camera import Camera
    from addon.core.render.renderer import SOURCES, Renderer
    from addon.core.render.settings import CHOICES, RenderSettings
    from addon.core.volumes import phantoms

    cl = import_pyopencl()
    intel, pocl = _cpu_on(cl, "Intel(R) OpenCL"), _cpu_on(cl, "Portable Computing Language")
    volume = getattr(phantoms, phantom)(40)
    tf, cam = preset_for(volume), Camera.orbit_volume(volume)
    assert set(SOURCES) | {"AUTO"} == set(CHOICES)
    worst = {}
    # 16 lanes (one AVX-512 register) on Intel against PoCL's 8: PoCL itself is not run at 16 here (it
    # once crashed there; tests/test_fast_paths.py compares 16 with 8 in a child process)
    for lanes, pocl_lanes in ((1, 1), (8, 8), (16, 8)):
        on_intel, on_pocl = Renderer(intel, lanes=lanes), Renderer(pocl, lanes=pocl_lanes)
        for layout in ("dense", "sparse"):
            settings = RenderSettings(width=48, height=40, step=0.5, layout=layout)
            for variant in CHOICES:
                a = on_intel.render(volume, tf, cam, settings, variant)
                b = on_pocl.render(volume, tf, cam, settings, variant)
                assert a.layout == b.layout == layout
                assert np.isfinite(a.image).all()
                diff = np.abs(a.image - b.image).max(axis=-1)
                worst[(lanes, layout, variant)] = (float(diff.max()), float((diff > TOLERANCE).mean()))
                assert a.counters["rays_launched"] == b.counters["rays_launched"]
    # Two compilers, two float maths (FMA contraction, their own exp/pow): far below one 8-bit step.
    # Early ray termination is a threshold: a ray a rounding apart stops one sample earlier or later,
    # which changes that pixel by at most the 1 - 0.98 still transparent, so ERT's variants may have a
    # few such pixels.
    ert = {"ERT", "FAST", "AUTO"}
    bad = {k: v for k, v in worst.items()
           if (v[0] > TOLERANCE and k[2] not in ert) or v[0] > 0.02 or v[1] > 0.001}
    assert not bad, f"Intel against PoCL, (max abs difference, fraction of pixels above {TOLERANCE}): {bad}"


#: Largest difference of a pixel's premultiplied RGBA between the two drivers (an 8-bit step is 3.9e-3).
TOLERANCE = 2e-4


def test_the_choice_follows_the_medians_beyond_the_noise_margin():
    from bench.drivers import MARGIN, choose

    def rows(times: dict) -> list[dict]:
        return [{"volume": v, "variant": var, "platform": p, "lanes": n, "kernel_s": t * scale}
                for (p, n), t in times.items() for v, scale in (("engine_ct", 1.0), ("abdomen_ct", 2.0))
                for var in ("FAST", "AUTO")]

    pocl, intel = "Portable Computing Language", "Intel(R) OpenCL"
    clear = choose({"rows": rows({(pocl, 1): 0.9, (pocl, 8): 0.5, (intel, 1): 0.3, (intel, 8): 0.6})})
    assert clear["order"] == [intel, pocl] and clear["drivers"][intel]["lanes"] == 1
    assert clear["drivers"][pocl]["lanes"] == 8 and clear["cases"] == 4
    assert clear["drivers"][intel]["fast_s"] == {"1": 0.3, "8": 0.6}
    close = choose({"rows": rows({(pocl, 1): 0.9, (pocl, 8): 0.5, (intel, 1): 0.5 / (MARGIN - 0.05),
                                  (intel, 8): 0.6})})
    assert close["order"] == [pocl, intel] and "within" in close["reasons"][-1]  # not a measured difference
    # 1 lane a little faster than 8 is not enough to leave the standing 8
    assert choose({"rows": rows({(pocl, 1): 0.48, (pocl, 8): 0.5})})["drivers"][pocl]["lanes"] == 8
    failed = rows({(pocl, 8): 0.5, (intel, 8): 0.1})
    failed[0]["kernel_s"] = None  # a case one driver failed is left out of every mean
    assert choose({"rows": failed})["cases"] == 3
    # BVR (nobody's pick for speed) does not decide the default, however fast one lane runs it
    slow_bvr = rows({(pocl, 8): 0.5, (intel, 8): 0.6}) + [
        {"volume": "engine_ct", "variant": "BVR", "platform": intel, "lanes": 8, "kernel_s": 1e-3},
        {"volume": "engine_ct", "variant": "BVR", "platform": pocl, "lanes": 8, "kernel_s": 9.0}]
    assert choose({"rows": slow_bvr})["order"][0] == pocl


def test_another_lane_count_replaces_eight_only_beyond_the_lanes_margin():
    from bench.drivers import LANES_MARGIN, UNMEASURED_LANES, choose

    intel = "Intel(R) OpenCL"

    def rows(t8: float, t16: float) -> list[dict]:
        return [{"volume": v, "variant": var, "platform": intel, "lanes": n, "kernel_s": t * scale}
                for n, t in ((1, 0.9), (8, t8), (16, t16)) for v, scale in (("engine_ct", 1.0), ("abdomen_ct", 3.0))
                for var in ("FAST", "AUTO")]

    won = choose({"rows": rows(0.5, 0.5 / (LANES_MARGIN + 0.02))})
    assert won["drivers"][intel]["lanes"] == 16 and won["lanes_margin"] == LANES_MARGIN
    assert f"needs x{LANES_MARGIN:.2f}" in won["reasons"][0]
    assert choose({"rows": rows(0.5, 0.5 / (LANES_MARGIN - 0.02))})["drivers"][intel]["lanes"] == 8  # within the noise
    # PoCL's 16 (it crashed once) is never measured, so never chosen, whatever another machine measured
    assert 16 in UNMEASURED_LANES["Portable Computing Language"]
