"""The extension zip: manifest, build with Blender's tool, contents, install and run, uninstall.

The zip is built for linux-x64 only, into a temporary folder, with the same code as
``make extension`` (tools/build_extension.py).  Wheels are downloaded from PyPI once and kept in
``wheels/``; without network the build tests are skipped.  Installation runs in a separate
Python that sees only bpy and numpy, so the extension must work from its bundled wheels, the way
it does in a real Blender (where the dev-repo copy from the ``blender`` fixture also does not
clash with the installed one: both have the id ``volray``).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import build_extension

pytestmark = pytest.mark.blender

PLATFORM = "linux-x64"
# Top-level entries a zip may hold; anything else (tests, docs, samples...) is a leak.
SHIPPED = {"__init__.py", "addon", "kernels", "wheels", "blender_manifest.toml", "LICENSE"}
BUNDLED = ("pyopencl", "pytools", "platformdirs", "typing_extensions", "siphash24", "nibabel",
           "nrrd", "pydicom", "tifffile")


def manifest() -> dict:
    with open(ROOT / "blender_manifest.toml", "rb") as fh:
        return tomllib.load(fh)


# ----------------------------------------------------------------------------------------------
# Offline checks


def test_manifest_fields():
    m = manifest()
    assert m["schema_version"] == "1.0.0"
    assert (m["id"], m["name"], m["version"], m["type"]) == ("volray", "Volray", "0.1.0", "add-on")
    assert m["blender_version_min"] == "4.2.0"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert len(m["tagline"]) <= 64 and m["tagline"][-1].isalnum()
    assert set(m["platforms"]) == {"linux-x64", "windows-x64", "macos-x64", "macos-arm64"}
    assert m["permissions"]["files"]
    assert (ROOT / "LICENSE").is_file()


def test_manifest_wheels_match_pins():
    """One wheel per pin for every platform and both Pythons; nothing else (no numpy)."""
    assert build_extension.check_manifest() == []
    names = build_extension.manifest_wheel_names()
    assert not [n for n in names if n.startswith("numpy-")]
    for platform in manifest()["platforms"]:
        for py in ("cp311", "cp313"):
            tags = build_extension.WHEEL_PLATFORMS[platform]
            assert [n for n in names if n.startswith("pyopencl-") and f"-{py}-" in n
                    and any(t in n for t in tags)], (platform, py)


def test_source_manifest_validates():
    """Blender's own validator accepts the manifest (it does not need the wheel files)."""
    build_extension.validate(ROOT)


def test_source_tree_runs_as_extension(blender: str, clean_scene):
    """The conftest fixtures: the tree enabled from the dev repository, then an empty scene."""
    import bpy

    assert blender == "bl_ext.dev.volray"
    layer = sys.modules[f"{blender}.addon.blender"]
    assert layer.__package__ == f"{blender}.addon.blender"
    assert len(clean_scene.objects) == 0
    assert bpy.ops.volray.device_info() == {"FINISHED"}


# ----------------------------------------------------------------------------------------------
# The built zip


KERNELS_AT_BUILD: set[str] = set()


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    # Listed before the build: the tree may change while the suite runs (others editing).
    KERNELS_AT_BUILD.update(f"kernels/{p.name}" for p in (ROOT / "kernels").glob("*.cl"))
    try:
        (zip_path,) = build_extension.build([PLATFORM], out, frozen=True)
    except build_extension.DownloadError as exc:
        pytest.skip(f"cannot download the bundled wheels from PyPI (no network?): {exc}")
    return zip_path


def test_zip_contents(linux_zip: Path):
    with zipfile.ZipFile(linux_zip) as zf:
        names = zf.namelist()
        generated = zf.read("blender_manifest.toml").decode()
    top = {n.split("/", 1)[0] for n in names}
    assert top <= SHIPPED, f"unexpected files in the zip: {sorted(top - SHIPPED)}"
    assert "__init__.py" in names and "addon/__init__.py" in names
    assert "addon/core/__init__.py" in names
    # The staging tree plants canaries (a .pyc, a dot-folder, a test file): all must stay out.
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc") or "canary" in n]
    assert KERNELS_AT_BUILD and KERNELS_AT_BUILD <= set(names), sorted(KERNELS_AT_BUILD - set(names))
    assert (ROOT / "bench" / "compare.py").is_file(), "the staging tree copies the checkout's bench/"
    assert not [n for n in names if n.startswith("bench/") or "/bench/" in n], "the harness stays out of the zip"
    wheels = [n for n in names if n.startswith("wheels/")]
    for py in ("cp311", "cp313"):
        for project in ("pyopencl", "siphash24"):
            assert [w for w in wheels if w.startswith(f"wheels/{project}-") and f"-{py}-" in w
                    and "manylinux" in w], (project, py)
    assert not [w for w in wheels if "win_amd64" in w or "macosx" in w]
    assert not [w for w in wheels if w.startswith("wheels/numpy-")]
    assert 'platforms = ["linux-x64"]' in generated
    assert linux_zip.stat().st_size < build_extension.MAX_ZIP_MB * 2**20


def test_zip_has_no_harness_code(linux_zip: Path):
    """No benchmark code rides along: nothing of bench/, and no Python file that imports VTK or matplotlib."""
    with zipfile.ZipFile(linux_zip) as zf:
        sources = {n: zf.read(n).decode("utf-8", "replace") for n in zf.namelist()
                   if n.endswith(".py") and not n.startswith("wheels/")}
    assert "addon/core/measure/benchmark.py" in sources, "the panel's Table 1 benchmark stays in the core"
    pattern = re.compile(r"^\s*(import|from)\s+(vtk|vtkmodules|matplotlib)\b", re.MULTILINE)
    assert not [n for n, text in sources.items() if pattern.search(text)]


INSTALL_SCRIPT = r"""
import importlib, json, os, sys, traceback
sys.path.insert(0, os.environ["VOLRAY_ISOLATED_PATH"])
import bpy

result = {"python": list(sys.version_info[:2]),
          "local": os.path.join(os.environ["BLENDER_USER_RESOURCES"], "extensions")}
module = "bl_ext.user_default.volray"


def step(name, fn):
    try:
        result[name] = fn()
    except Exception:
        result[name] = traceback.format_exc()


step("install", lambda: sorted(bpy.ops.extensions.package_install_files(
    filepath=os.environ["VOLRAY_ZIP"], repo="user_default", enable_on_install=True)))
result["enabled"] = module in bpy.context.preferences.addons
step("device_info", lambda: sorted(bpy.ops.volray.device_info()))
origins = {}
for name in json.loads(os.environ["VOLRAY_BUNDLED"]):
    step("origin", lambda: importlib.import_module(name).__file__)
    origins[name] = result.pop("origin")
result["origins"] = origins
repos = bpy.context.preferences.extensions.repos
repo_index = [r.module for r in repos].index("user_default")
step("uninstall", lambda: sorted(bpy.ops.extensions.package_uninstall(
    repo_index=repo_index, pkg_id="volray")))
result["enabled_after"] = module in bpy.context.preferences.addons
result["dir_after"] = os.path.exists(os.path.join(repos[repo_index].directory, "volray"))
print("RESULT " + json.dumps(result))
"""


def _isolated_path(tmp_path: Path) -> Path:
    """A folder exposing only bpy and numpy from this environment (as Blender provides them)."""
    spec = importlib.util.find_spec("bpy")
    assert spec is not None and spec.origin
    site = Path(spec.origin).parents[1]
    iso = tmp_path / "isolated"
    iso.mkdir()
    for entry in site.iterdir():
        if entry.name == "bpy" or entry.name.split("-")[0].split(".")[0] in {"bpy", "numpy"}:
            (iso / entry.name).symlink_to(entry)
    return iso


def _opencl_vendors(tmp_path: Path) -> dict[str, str]:
    """Point the bundled pyopencl's ICD loader at this environment's PoCL CPU driver, if any."""
    spec = importlib.util.find_spec("pyopencl")
    if spec is None or not spec.origin:
        return {}
    libs = sorted((Path(spec.origin).parent / ".libs").glob("libpocl*.so*"))
    if not libs:
        return {}
    vendors = tmp_path / "vendors"
    vendors.mkdir()
    (vendors / "pocl.icd").write_text(f"{libs[0]}\n")
    return {"OCL_ICD_VENDORS": str(vendors)}


def test_install_run_uninstall(linux_zip: Path, tmp_path: Path):
    user = tmp_path / "blender-user"
    user.mkdir()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user), VOLRAY_ZIP=str(linux_zip),
               VOLRAY_ISOLATED_PATH=str(_isolated_path(tmp_path)),
               VOLRAY_BUNDLED=json.dumps(BUNDLED), **_opencl_vendors(tmp_path))
    env.pop("PYTHONPATH", None)
    # -S: no site-packages, so every module but bpy and numpy must come from the bundled wheels.
    proc = subprocess.run([sys.executable, "-S", "-c", INSTALL_SCRIPT], env=env, cwd=tmp_path,
                          check=False,
                          capture_output=True, text=True, timeout=600)
    lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    log = f"{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    assert proc.returncode == 0 and lines, log
    result = json.loads(lines[-1][len("RESULT "):])

    assert result["install"] == ["FINISHED"], f"install: {result['install']}\n{log}"
    assert result["enabled"], f"not enabled after install\n{log}"
    for name, origin in result["origins"].items():
        assert origin.startswith(result["local"]), f"{name} is not from the bundled wheels: {origin}"
    assert result["device_info"] == ["FINISHED"], f"volray.device_info: {result['device_info']}"
    assert result["uninstall"] == ["FINISHED"], f"uninstall: {result['uninstall']}\n{log}"
    assert not result["enabled_after"], "still enabled after uninstall"
    assert not result["dir_after"], "files left after uninstall"
