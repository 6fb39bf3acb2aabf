"""``addon.core`` is bpy-free: every module imports in a plain Python with Blender's modules blocked.

Each check runs in a fresh interpreter (``python -c``), because this test process may already
have imported bpy for other tests.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "addon" / "core"

# Modules that only exist inside Blender; `sys.modules[name] = None` makes importing them fail.
BLENDER_MODULES = ("bpy", "_bpy", "bmesh", "mathutils", "gpu", "bpy_extras", "addon_utils")

PRELUDE = f"""
import importlib, json, sys, traceback
for name in {BLENDER_MODULES!r}:
    sys.modules[name] = None
sys.path.insert(0, {str(ROOT)!r})
"""


def core_modules() -> list[str]:
    """Dotted names of every package and module under addon/core."""
    names = []
    for path in sorted(CORE.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        rel = path.relative_to(ROOT).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        names.append(".".join(parts))
    return names


def run_python(code: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", PRELUDE + code], cwd=ROOT, check=False,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"the interpreter failed:\n{proc.stdout}\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_core_has_modules():
    names = core_modules()
    assert "addon.core" in names
    assert len(names) > 1, names


def test_every_core_module_imports_without_bpy():
    names = core_modules()
    result = run_python(f"""
failed = {{}}
for name in {names!r}:
    try:
        importlib.import_module(name)
    except BaseException:
        failed[name] = traceback.format_exc()
print(json.dumps({{"failed": failed}}))
""")
    failed = result["failed"]
    assert not failed, "core modules that fail without bpy:\n" + "\n".join(
        f"--- {name}\n{tb}" for name, tb in failed.items())


def test_core_import_is_light():
    """Importing the packages loads neither OpenCL nor the Blender layer."""
    result = run_python("""
import addon, addon.core
print(json.dumps({"loaded": sorted(m for m in sys.modules
                                   if m.split(".")[0] in {"pyopencl", "addon"})}))
""")
    loaded = result["loaded"]
    assert not [m for m in loaded if m.startswith("pyopencl")], loaded
    assert "addon.blender" not in loaded, loaded
