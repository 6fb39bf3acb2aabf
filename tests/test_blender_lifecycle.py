"""Enabling, disabling and enabling again: nothing stale, nothing doubled; operators' poll, tooltips, undo.

The lifecycle test disables the session's extension and always enables it
again (in ``finally``), so the ``blender`` fixture still holds for the tests
that run after it.
"""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.blender

#: Operators that work on the active volume object: without one, their buttons are greyed out.
NEEDS_VOLUME = ("evic", "render", "benchmark", "preview", "ramp_fit_window")
#: Operators that change data (scene settings, results, images, objects, texts) and so go on the undo stack.
CHANGES_DATA = ("import_volume", "evic", "render", "benchmark", "preview", "show_image", "export_table",
                "ramp_from_preset", "ramp_fit_window", "set_device")


def extension_classes(module_name: str) -> list[type]:
    return list(sys.modules[f"{module_name}.addon.blender"].CLASSES)


def registered(cls) -> bool:
    """Registered with Blender; panels, operators and the file handler are also reachable by name."""
    import bpy

    by_name = getattr(bpy.types, cls.__name__, None) is not None
    if issubclass(cls, (bpy.types.Panel, bpy.types.Operator, bpy.types.FileHandler)):
        assert by_name == cls.is_registered, cls.__name__
    return cls.is_registered


def import_menu_entries(module_name: str) -> int:
    import bpy

    menu_import = sys.modules[f"{module_name}.addon.blender.ops.import_volume"].menu_import
    return sum(f is menu_import for f in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize())


def operator_exists(name: str) -> bool:
    import bpy

    try:
        getattr(bpy.ops.volray, name).get_rna_type()
    except KeyError:
        return False
    return True


def assert_enabled(module_name: str) -> None:
    import bpy

    classes = extension_classes(module_name)
    assert all(registered(cls) for cls in classes), [c.__name__ for c in classes if not registered(c)]
    assert hasattr(bpy.types.Scene, "volray") and hasattr(bpy.types.Scene, "volray_results")
    assert operator_exists("render") and registered(bpy.types.VOLRAY_FH_import_volume)
    assert import_menu_entries(module_name) == 1
    assert module_name in bpy.context.preferences.addons


def test_disable_and_enable_leave_nothing_stale(blender):
    import addon_utils
    import bpy

    assert_enabled(blender)
    classes = extension_classes(blender)
    bpy.context.scene.volray.width = 77  # stored in the scene: must come back with the properties
    errors: list[BaseException] = []
    try:
        for _ in range(2):  # twice: a second cycle shows up what the first one left behind
            addon_utils.disable(blender, default_set=True, handle_error=errors.append)
            assert not errors, errors
            left = [cls.__name__ for cls in classes if registered(cls)]
            assert not left, f"still registered after disable: {left}"
            assert not hasattr(bpy.types.Scene, "volray") and not hasattr(bpy.types.Scene, "volray_results")
            assert not operator_exists("render") and not operator_exists("import_volume")
            assert "volray" not in dir(bpy.ops)
            assert import_menu_entries(blender) == 0
            assert blender not in bpy.context.preferences.addons
            assert sys.modules[f"{blender}.addon.blender"]._cli is None, "blender --command volray is gone"

            module = addon_utils.enable(blender, default_set=True, handle_error=errors.append)
            assert not errors and module is not None, errors
            assert_enabled(blender)
            assert bpy.context.scene.volray.width == 77
            if hasattr(bpy.utils, "register_cli_command"):
                assert sys.modules[f"{blender}.addon.blender"]._cli is not None, "blender --command volray"
    finally:
        if blender not in bpy.context.preferences.addons:
            addon_utils.enable(blender, default_set=True)
        bpy.context.scene.volray.width = 256
    assert_enabled(blender)


def test_operators_need_a_volume_and_say_what_they_do(blender, clean_scene, tmp_path):
    import bpy

    ops = sys.modules[f"{blender}.addon.blender.ops"]
    for cls in ops.CLASSES:
        name = cls.bl_idname.split(".")[1]
        assert (cls.__doc__ or "").strip(), f"{cls.bl_idname} needs a docstring: it is the button's tooltip"
        assert getattr(bpy.ops.volray, name).get_rna_type().description == cls.__doc__.strip()
        assert "REGISTER" in cls.bl_options
        assert ("UNDO" in cls.bl_options) == (name in CHANGES_DATA), cls.bl_idname
    for name in NEEDS_VOLUME:
        assert not getattr(bpy.ops.volray, name).poll(), f"volray.{name} must not run without a volume"
        with pytest.raises(RuntimeError, match="poll"):
            getattr(bpy.ops.volray, name)()
    assert not bpy.ops.volray.show_image.poll() and not bpy.ops.volray.export_table.poll()

    # A mesh is not a volume either.
    bpy.ops.mesh.primitive_cube_add()
    assert not any(getattr(bpy.ops.volray, name).poll() for name in NEEDS_VOLUME)

    path = tmp_path / "tiny.npy"
    np.save(path, np.arange(8**3, dtype=np.float32).reshape(8, 8, 8))
    assert bpy.ops.volray.import_volume(filepath=str(path)) == {"FINISHED"}
    assert all(getattr(bpy.ops.volray, name).poll() for name in NEEDS_VOLUME)


def test_unregister_drops_cached_voxels(blender, tmp_path):
    """Disabling frees the session's voxels (and OpenCL contexts); they are read again when needed."""
    import addon_utils
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    path = tmp_path / "tiny.npy"
    np.save(path, np.arange(8**3, dtype=np.float32).reshape(8, 8, 8))
    assert bpy.ops.volray.import_volume(filepath=str(path)) == {"FINISHED"}
    objects = importlib.import_module(f"{blender}.addon.blender.volume_objects")
    assert objects.cached_bytes() > 0
    try:
        addon_utils.disable(blender, default_set=True)
        assert objects.cached_bytes() == 0
    finally:
        addon_utils.enable(blender, default_set=True)
    vol = objects.voxels_of(bpy.context.active_object)  # read back from the cached .vdb
    assert vol.shape_xyz == (8, 8, 8) and vol.value_range[1] == 511.0
