"""Shared test setup: a private Blender user folder, the project on ``sys.path``, Blender fixtures.

``bpy`` is imported only inside the fixtures, so tests of ``addon.core`` run in any Python.
Blender tests take ``blender`` (the extension enabled once per session from this source tree),
``clean_scene`` (an empty scene per test) and ``modules`` (the extension's own modules by name).
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXTENSION_ID = "volray"
DEV_REPO = "dev"
EXTENSION_MODULE = f"bl_ext.{DEV_REPO}.{EXTENSION_ID}"

# Blender reads BLENDER_USER_RESOURCES once, when bpy is imported: preferences, extensions and
# caches then go to a throw-away folder instead of the user's home.  So this must run before any
# test module is collected, and nothing may have imported bpy yet.
if "bpy" in sys.modules:
    raise RuntimeError("bpy was imported before tests/conftest.py could set BLENDER_USER_RESOURCES")
_USER_RESOURCES = tempfile.mkdtemp(prefix="volray-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _USER_RESOURCES
atexit.register(shutil.rmtree, _USER_RESOURCES, ignore_errors=True)

# `import addon.core...` must find the project's package as a top-level one (pyproject's
# `pythonpath` does the same for pytest; this covers other ways of loading the conftest).
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


class _RootIsNotATestPackage:
    """Collect the project root as a plain folder, not as a package.

    The root's ``__init__.py`` is the extension's entry point (``from .addon import ...``).
    pytest would import it to set up a package named after the checkout folder, which fails
    when that name is not an identifier (CI clones into any folder).  A plugin, not a conftest
    hook, because conftest collection hooks only apply below the conftest's own folder.
    """

    @pytest.hookimpl(tryfirst=True)
    def pytest_collect_directory(self, path: Path, parent: pytest.Collector):
        if path == ROOT:
            return pytest.Dir.from_parent(parent, path=path)
        return None


def pytest_configure(config: pytest.Config) -> None:
    config.pluginmanager.register(_RootIsNotATestPackage(), "volray-root-is-not-a-package")


#: The session's exit status, for :func:`pytest_unconfigure`.
_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """Leave at once after the report where bpy 4.x was loaded: its process can hang at exit.

    Seen with bpy 4.5.18 after the whole suite: a C++ global's destructor destroys the condition
    variable Blender's ``delayed_close`` thread still waits on, and glibc's ``pthread_cond_destroy``
    then waits for that waiter for ever (docs/compatibility.md). Everything is reported and written
    by now; only the user folder is removed first, since ``os._exit`` runs no ``atexit`` handler.
    """
    bpy = sys.modules.get("bpy")
    if bpy is None or not _EXIT_STATUS or tuple(bpy.app.version) >= (5, 0, 0):
        return
    shutil.rmtree(_USER_RESOURCES, ignore_errors=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS[-1])


def _raise_first(errors: list[BaseException], what: str) -> None:
    if errors:
        raise RuntimeError(f"{what} failed: {errors[0]!r}") from errors[0]


@pytest.fixture(scope="session")
def blender(tmp_path_factory: pytest.TempPathFactory):
    """Enable the source tree as the extension ``bl_ext.dev.volray``; yields that module name.

    A user repository ``dev`` points at a folder holding only a symlink ``volray`` -> project
    root, so Blender imports the tree exactly as it would an installed extension (same
    ``__package__``, relative imports), without building a zip.
    """
    bpy = pytest.importorskip("bpy", reason="Blender tests need the bpy module (make setup)")
    import addon_utils

    if hasattr(bpy.utils, "expose_bundled_modules"):  # Blender 4.4+: makes `import openvdb` work
        bpy.utils.expose_bundled_modules()

    repo_dir = tmp_path_factory.mktemp("extensions-dev")
    (repo_dir / EXTENSION_ID).symlink_to(ROOT, target_is_directory=True)
    repos = bpy.context.preferences.extensions.repos
    repo = repos.new(name="Volray dev", module=DEV_REPO, custom_directory=str(repo_dir),
                     source="USER")

    errors: list[BaseException] = []
    module = addon_utils.enable(EXTENSION_MODULE, default_set=True, handle_error=errors.append)
    _raise_first(errors, f"enabling {EXTENSION_MODULE}")
    assert module is not None and module.__name__ == EXTENSION_MODULE
    # Relative imports resolve inside the extension's package, not a top-level `addon`.
    addon_pkg = sys.modules[f"{EXTENSION_MODULE}.addon"]
    assert addon_pkg.__package__ == f"{EXTENSION_MODULE}.addon", addon_pkg.__package__
    assert EXTENSION_MODULE in bpy.context.preferences.addons

    yield EXTENSION_MODULE

    errors.clear()
    addon_utils.disable(EXTENSION_MODULE, default_set=True, handle_error=errors.append)
    repos.remove(repo)
    _raise_first(errors, f"disabling {EXTENSION_MODULE}")


@pytest.fixture
def clean_scene(blender: str):
    """An empty scene (``read_homefile(use_empty=True)``) with the extension still enabled."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    assert blender in bpy.context.preferences.addons, "resetting the file disabled the extension"
    yield bpy.context.scene


@pytest.fixture
def modules(blender: str):
    """``modules("core.render")``: the extension's own modules (the package Blender imported, not the
    top-level ``addon``), so a test reaches the objects Blender's operators and engine use."""
    import importlib

    def get(name: str):
        return importlib.import_module(f"{blender}.addon.{name}")

    return get
