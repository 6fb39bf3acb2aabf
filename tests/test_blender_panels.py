"""Panels and the colour-ramp transfer function, headless.

Every panel's ``draw()`` runs against :class:`LayoutRecorder`, a stand-in for
``UILayout`` that checks each call against Blender's own RNA: the method and
its keyword arguments exist on ``UILayout``, every ``prop`` names a property
of its data, every ``operator`` a registered operator (and every property set
on its button a property of that operator), every icon a real icon.  A typo
in a panel therefore fails here instead of printing a warning in the UI.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.blender


def _ui_function(name: str):
    import bpy

    functions = bpy.types.UILayout.bl_rna.functions
    assert name in functions, f"UILayout has no method {name}()"
    return functions[name]


def _operator_rna(idname: str):
    import bpy

    module, name = idname.split(".")
    try:
        return getattr(getattr(bpy.ops, module), name).get_rna_type()
    except KeyError:
        raise AssertionError(f"no operator {idname} is registered") from None


class OperatorButton:
    """What ``layout.operator()`` returns: setting a property checks the operator has it."""

    def __init__(self, idname: str, log: list):
        object.__setattr__(self, "_rna", _operator_rna(idname))
        object.__setattr__(self, "_idname", idname)
        object.__setattr__(self, "_log", log)

    def __setattr__(self, name, value):
        assert name in self._rna.properties, f"operator {self._idname} has no property {name!r}"
        self._log.append(("operator_property", self._idname, name, value))


class LayoutRecorder:
    """A recording ``UILayout`` whose calls are checked against Blender's RNA."""

    SUBLAYOUTS = ("row", "column", "box", "grid_flow", "split", "column_flow")

    def __init__(self, log: list | None = None):
        object.__setattr__(self, "log", [] if log is None else log)

    # ----------------------------------------------------------------- checks
    def _check_call(self, method: str, kwargs: dict) -> None:
        params = _ui_function(method).parameters
        for key, value in kwargs.items():
            assert key in params, f"UILayout.{method}() has no argument {key!r}"
            if key == "icon":
                icons = params["icon"].enum_items.keys()
                assert value in icons, f"{value!r} is not a Blender icon"

    def __setattr__(self, name, value):
        import bpy

        assert name in bpy.types.UILayout.bl_rna.properties, f"UILayout has no attribute {name!r}"
        object.__setattr__(self, name, value)

    def __getattr__(self, name):
        import bpy

        if name in bpy.types.UILayout.bl_rna.properties:  # read before any set: Blender's default
            return bpy.types.UILayout.bl_rna.properties[name].default
        if name in self.SUBLAYOUTS:
            def sub(*args, **kwargs):
                assert not args, f"pass {name}() arguments by keyword"
                self._check_call(name, kwargs)
                self.log.append((name,))
                return LayoutRecorder(self.log)

            return sub
        raise AssertionError(f"the recorder does not know UILayout.{name}(); add it if Blender has it")

    # ----------------------------------------------------------------- calls
    def prop(self, data, property, **kwargs):
        self._check_call("prop", kwargs)
        assert property in data.bl_rna.properties or hasattr(data, property), \
            f"{data!r} has no property {property!r}"
        self.log.append(("prop", property))

    def operator(self, operator, **kwargs):
        self._check_call("operator", kwargs)
        self.log.append(("operator", operator, kwargs.get("text")))
        return OperatorButton(operator, self.log)

    def operator_menu_enum(self, operator, property, **kwargs):
        self._check_call("operator_menu_enum", kwargs)
        rna = _operator_rna(operator)
        assert property in rna.properties and rna.properties[property].type == "ENUM"
        self.log.append(("operator_menu_enum", operator, property))
        return OperatorButton(operator, self.log)  # Blender returns the button's operator properties

    def menu(self, menu, **kwargs):
        import bpy

        self._check_call("menu", kwargs)
        assert isinstance(getattr(bpy.types, menu, None), type) and issubclass(getattr(bpy.types, menu),
                                                                              bpy.types.Menu), f"no menu {menu}"
        self.log.append(("menu", menu, kwargs.get("text")))

    def label(self, **kwargs):
        self._check_call("label", kwargs)
        self.log.append(("label", kwargs.get("text", "")))

    def separator(self, **kwargs):
        self._check_call("separator", kwargs)

    def template_color_ramp(self, data, property, **kwargs):
        self._check_call("template_color_ramp", kwargs)
        assert property in data.bl_rna.properties, f"{data!r} has no property {property!r}"
        assert type(getattr(data, property)).__name__ == "ColorRamp"
        self.log.append(("template_color_ramp", data.name, property))


def draw(panel_name: str) -> list:
    """Run a registered panel's draw() on the current context; the recorded calls."""
    import bpy

    cls = getattr(bpy.types, panel_name)
    layout = LayoutRecorder()
    cls.draw(SimpleNamespace(layout=layout), bpy.context)
    return layout.log


def labels(log) -> list[str]:
    return [entry[1] for entry in log if entry[0] == "label"]


def operators(log) -> list[str]:
    return [entry[1] for entry in log if entry[0] == "operator"]


PANELS = {
    "VOLRAY_PT_viewport": ("VIEW_3D", None),
    "VOLRAY_PT_transfer": ("VIEW_3D", "VOLRAY_PT_viewport"),
    "VOLRAY_PT_render_settings": ("VIEW_3D", "VOLRAY_PT_viewport"),
    "VOLRAY_PT_evic_options": ("VIEW_3D", "VOLRAY_PT_viewport"),
    "VOLRAY_PT_results": ("IMAGE_EDITOR", None),
}


@pytest.fixture
def npy_volume(tmp_path):
    n = 20
    z, y, x = np.mgrid[:n, :n, :n]
    r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2)
    data = (np.clip(1 - np.abs(r - 6) / 2, 0, 1) * 200).astype(np.uint8)
    path = tmp_path / "shell.npy"
    np.save(path, data)
    return path


@pytest.fixture
def ramp_module(blender):
    return importlib.import_module(f"{blender}.addon.blender.transfer_ramp")


def import_volume(bpy, path):
    assert bpy.ops.volray.import_volume(filepath=str(path)) == {"FINISHED"}
    return bpy.context.active_object


def pixels(bpy, image_name: str) -> np.ndarray:
    img = bpy.data.images[image_name]
    out = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(out)
    return out


# ---------------------------------------------------------------------- registration
def test_panels_register_in_the_volray_tabs(blender):
    import bpy

    for name, (space, parent) in PANELS.items():
        cls = getattr(bpy.types, name)
        assert (cls.bl_space_type, cls.bl_region_type, cls.bl_category) == (space, "UI", "Volray"), name
        assert getattr(cls, "bl_parent_id", "") == (parent or ""), name
        assert cls.__doc__, f"{name} needs a docstring"


def test_the_recorder_catches_mistakes(clean_scene):
    """The stand-in is only worth something if it fails on a wrong name."""
    layout = LayoutRecorder()
    with pytest.raises(AssertionError, match="no property"):
        layout.prop(clean_scene.volray, "no_such_setting")
    with pytest.raises(AssertionError, match="no operator"):
        layout.operator("volray.no_such_operator")
    with pytest.raises(AssertionError, match="icon"):
        layout.label(text="x", icon="NO_SUCH_ICON")
    with pytest.raises(AssertionError, match="has no property"):
        layout.operator("volray.show_image").no_such_argument = 1
    with pytest.raises(AssertionError, match="no argument"):
        layout.row(no_such_argument=True)


# ---------------------------------------------------------------------- draw()
def test_panels_draw_without_a_volume_or_results(clean_scene):
    log = draw("VOLRAY_PT_viewport")
    assert "No volume selected" in labels(log)
    assert "volray.import_volume" in operators(log) and "volray.benchmark" in operators(log)
    log = draw("VOLRAY_PT_transfer")
    assert ("prop", "transfer") in log and not any(e[0] == "template_color_ramp" for e in log)
    for source in ("ORBIT", "SCENE", "VIEW"):
        clean_scene.volray.camera_source = source
        draw("VOLRAY_PT_render_settings")
    assert labels(draw("VOLRAY_PT_results")) == ["No results: render or benchmark a volume"]


def test_panels_draw_with_a_volume_and_results(clean_scene, npy_volume):
    import bpy

    obj = import_volume(bpy, npy_volume)
    log = draw("VOLRAY_PT_viewport")
    assert obj.name in labels(log)
    props = clean_scene.volray
    props.width = props.height = 16
    props.use_tvs = props.use_rbdv = True
    props.repeats = 1
    assert bpy.ops.volray.evic() == {"FINISHED"}
    assert any(text.startswith("EVIC") for text in labels(draw("VOLRAY_PT_viewport")))
    assert bpy.ops.volray.render() == {"FINISHED"}

    log = draw("VOLRAY_PT_results")
    rows = [e for e in log if e[0] == "operator" and e[1] == "volray.show_image"]
    assert len(rows) == len(clean_scene.volray_results.runs) == 4
    indices = [e[3] for e in log if e[0] == "operator_property"]
    variants = [clean_scene.volray_results.runs[i].variant for i in indices]
    assert variants == ["BVR", "TVS", "RBDV", "FAST"], "rows follow the thesis's variant order"
    assert any(text.startswith("TVS / RBDV x") for text in labels(log)), "TVS/RBDV ratio"
    assert "volray.export_table" in operators(log)
    texts = labels(log)
    assert texts.index(obj.name) < texts.index(next(t for t in texts if t.startswith("EVIC "))), \
        "the volume's box names it, then its EVIC"
    assert all(len(text) <= 32 for text in texts), f"every line fits the sidebar's default width: {texts}"
    # the variant buttons' tooltips carry what the narrow rows leave out
    show = bpy.types.VOLRAY_OT_show_image
    tip = show.description(bpy.context, SimpleNamespace(index=indices[0]))
    assert "parallel" in tip and clean_scene.volray_results.parallel_device_full.split(" (")[0] in tip

    clean_scene.volray_results.complete = False
    assert any("Incomplete" in text for text in labels(draw("VOLRAY_PT_results")))


def test_transfer_panel_shows_the_colour_ramp(clean_scene, npy_volume):
    import bpy

    import_volume(bpy, npy_volume)
    props = clean_scene.volray
    props.transfer = "RAMP"
    assert any("No ramp" in text for text in labels(draw("VOLRAY_PT_transfer")))
    assert bpy.ops.volray.ramp_from_preset(preset="ct-bone") == {"FINISHED"}
    log = draw("VOLRAY_PT_transfer")
    assert ("template_color_ramp", "Volray Transfer", "color_ramp") in log
    assert ("prop", "ramp_window_min") in log and "volray.ramp_fit_window" in operators(log)
    props.ramp_space = "NORMALIZED"
    assert ("prop", "ramp_window_min") not in draw("VOLRAY_PT_transfer")


# ---------------------------------------------------------------------- the ramp as a transfer function
def test_ramp_from_a_preset_renders_like_the_preset(clean_scene, npy_volume, ramp_module):
    import bpy

    import_volume(bpy, npy_volume)
    props = clean_scene.volray
    props.width = props.height = 20
    props.use_fast = False
    props.transfer = "industrial-ct"
    assert bpy.ops.volray.render() == {"FINISHED"}
    image = clean_scene.volray_results.runs[0].image
    preset_pixels = pixels(bpy, image)
    assert preset_pixels[3::4].max() > 0.05

    assert bpy.ops.volray.ramp_from_preset(preset="industrial-ct") == {"FINISHED"}
    assert props.transfer == "RAMP" and props.ramp_space == "NORMALIZED"
    tex = bpy.data.textures["Volray Transfer"]
    assert props.ramp == tex and tex.use_fake_user and len(tex.color_ramp.elements) == 5
    assert bpy.ops.volray.render() == {"FINISHED"}
    assert np.abs(pixels(bpy, image) - preset_pixels).max() < 1e-5

    # Editing the ramp changes the render: no stale copy of the function is kept anywhere.
    for stop in tex.color_ramp.elements:
        stop.color = (stop.color[0], stop.color[1], stop.color[2], 0.0)
    assert bpy.ops.volray.render() == {"FINISHED"}
    assert pixels(bpy, image)[3::4].max() == 0.0


def test_ramp_data_window_maps_onto_data_values(clean_scene, ramp_module, blender):
    import bpy

    transfer = importlib.import_module(f"{blender}.addon.core.look.transfer")
    assert bpy.ops.volray.ramp_from_preset(preset="ct-bone") == {"FINISHED"}
    props = clean_scene.volray
    assert props.ramp_space == "DATA"
    assert (props.ramp_window_min, props.ramp_window_max) == (-1000.0, 3071.0)
    tf = ramp_module.ramp_transfer(props)
    bone = transfer.preset("ct-bone")
    assert tf.space == "data" and len(tf.points) == len(bone.points)
    # float32 ramp positions over a 4071 HU window: well under a tenth of a Hounsfield unit.
    assert np.abs(np.array(tf.points) - np.array(bone.points)).max() < 1e-3 * 4071
    for value_range in ((-1024.0, 3071.0), (-200.0, 1500.0)):
        assert np.abs(tf.rgba_table(value_range) - bone.rgba_table(value_range)).max() < 1e-5

    props.ramp_window_min, props.ramp_window_max = 0.0, 500.0
    tf = ramp_module.ramp_transfer(props)
    assert tf.points[0][0] == 0.0 and tf.points[-1][0] == pytest.approx(500.0)
    props.ramp_space = "NORMALIZED"
    tf = ramp_module.ramp_transfer(props)
    assert tf.space == "normalized" and tf.points[-1][0] == pytest.approx(1.0)


def test_non_linear_ramps_are_sampled(clean_scene, ramp_module):
    import bpy

    assert bpy.ops.volray.ramp_from_preset(preset="grayscale") == {"FINISHED"}
    props = clean_scene.volray
    ramp = props.ramp.color_ramp
    ramp.interpolation = "CONSTANT"
    tf = ramp_module.ramp_transfer(props)
    assert len(tf.points) == ramp_module.RAMP_SAMPLES
    table = tf.rgba_table((0.0, 1.0), size=101)
    expected = np.array([ramp.evaluate(x) for x in np.linspace(0, 1, 101)])
    # Constant steps sampled every 1/256 of the axis: exact away from the one jump.
    assert (np.abs(table - expected).max(axis=1) < 1e-6).sum() >= 99


def test_ramp_errors_are_reported(clean_scene, npy_volume):
    import bpy

    import_volume(bpy, npy_volume)
    props = clean_scene.volray
    props.transfer = "RAMP"
    props.width = props.height = 8
    before = len(clean_scene.volray_results.runs)
    with pytest.raises(RuntimeError, match="no colour ramp"):
        bpy.ops.volray.render()
    assert bpy.ops.volray.ramp_from_preset(preset="mr") == {"FINISHED"}
    props.ramp_space = "DATA"
    props.ramp_window_min = props.ramp_window_max = 5.0
    with pytest.raises(RuntimeError, match="data window is empty"):
        bpy.ops.volray.render()
    assert len(clean_scene.volray_results.runs) == before

    bpy.ops.wm.read_homefile(use_empty=True)
    with pytest.raises(RuntimeError, match="Auto needs an active volume"):
        bpy.ops.volray.ramp_from_preset(preset="auto")


def test_fit_window_takes_the_volume_range(clean_scene, npy_volume):
    import bpy

    import_volume(bpy, npy_volume)
    assert bpy.ops.volray.ramp_fit_window() == {"FINISHED"}
    props = clean_scene.volray
    assert props.ramp_space == "DATA"
    assert (props.ramp_window_min, props.ramp_window_max) == (0.0, 200.0)


def test_ramp_survives_save_and_reopen(clean_scene, tmp_path):
    import bpy

    assert bpy.ops.volray.ramp_from_preset(preset="smoke") == {"FINISHED"}
    path = tmp_path / "ramp.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    props = bpy.context.scene.volray
    assert props.transfer == "RAMP" and props.ramp is not None
    assert len(props.ramp.color_ramp.elements) == 3


# ---------------------------------------------------------------------- the render engine's panels
def test_render_properties_and_object_data_panels_draw(clean_scene, npy_volume):
    import bpy

    clean_scene.render.engine = "VOLRAY"
    log = draw("VOLRAY_PT_engine")
    assert "Volume objects only, no meshes" in labels(log)
    for name in ("engine_variant", "layout_choice", "step", "ert_threshold"):
        assert ("prop", name) in log
    assert any(e[0] == "menu" and e[1] == "VOLRAY_MT_devices" for e in log)
    clean_scene.render.film_transparent = False
    if clean_scene.world is None:
        clean_scene.world = bpy.data.worlds.new("World")
    log = draw("VOLRAY_PT_engine_film")
    assert ("prop", "film_transparent") in log and ("prop", "color") in log
    clean_scene.render.film_transparent = True
    assert ("prop", "color") not in draw("VOLRAY_PT_engine_film")

    obj = import_volume(bpy, npy_volume)
    assert bpy.types.VOLRAY_PT_volume_transfer.poll(bpy.context)
    log = draw("VOLRAY_PT_volume_transfer")
    assert ("prop", "transfer") in log and any(text.startswith("Scene default") for text in labels(log))
    obj.volray.transfer = "RAMP"
    log = draw("VOLRAY_PT_volume_transfer")
    assert ("operator_property", "volray.ramp_from_preset", "target", "OBJECT") in log
    assert "No ramp yet: pick Ramp from Preset" in labels(log)
    assert bpy.ops.volray.ramp_from_preset(preset="ct-bone", target="OBJECT") == {"FINISHED"}
    assert obj.volray.ramp.name == f"Volray Transfer {obj.name}" and clean_scene.volray.ramp is None
    log = draw("VOLRAY_PT_volume_transfer")
    assert any(e[0] == "template_color_ramp" for e in log)
    assert ("operator_property", "volray.ramp_fit_window", "target", "OBJECT") in log
    assert bpy.ops.volray.ramp_fit_window(target="OBJECT") == {"FINISHED"}
    assert obj.volray.ramp_space == "DATA" and obj.volray.ramp_window_max == 200.0


def test_the_device_is_chosen_from_a_dropdown_with_automatic_first(clean_scene, blender):
    import bpy

    menus = importlib.import_module(f"{blender}.addon.blender.device_menu")
    log = draw("VOLRAY_PT_render_settings")
    assert ("menu", "VOLRAY_MT_devices", "Automatic") in log and ("prop", "device") not in log
    layout = LayoutRecorder()
    bpy.types.VOLRAY_MT_devices.draw(SimpleNamespace(layout=layout), bpy.context)
    entries = [e for e in layout.log if e[0] == "operator_property" and e[2] == "spec"]
    devices = [e[3] for e in entries if e[3]]
    assert entries[0][3] == "" and devices, "Automatic, then the detected devices"
    spec = devices[0]
    assert bpy.ops.volray.set_device(spec=spec) == {"FINISHED"} and clean_scene.volray.device == spec
    label = menus.device_label(spec)
    assert "(R)" not in label and "pthread" not in label, label
    assert ("menu", "VOLRAY_MT_devices", label) in draw("VOLRAY_PT_engine")
    tip = bpy.types.VOLRAY_OT_set_device.description(bpy.context, SimpleNamespace(spec=spec, refresh=False))
    assert spec in tip and "compute units" in tip
    assert bpy.ops.volray.set_device(spec="") == {"FINISHED"} and clean_scene.volray.device == ""
    clean_scene.volray.device = "gpu"  # what a script may write stays readable
    assert menus.device_label("gpu") == "gpu"
    prefs = bpy.context.preferences.addons[blender].preferences
    assert bpy.ops.volray.set_device(spec=spec, target="PREFERENCES") == {"FINISHED"} and prefs.device == spec
    prefs.device = ""
    # a refresh must not stick to the operator: the next pick sets the device
    assert bpy.ops.volray.set_device(refresh=True) == {"FINISHED"}
    assert bpy.ops.volray.set_device(spec=spec) == {"FINISHED"} and clean_scene.volray.device == spec
    for name in ("spec", "target", "refresh"):
        assert bpy.ops.volray.set_device.get_rna_type().properties[name].is_skip_save, name


def test_without_opencl_the_dropdown_offers_automatic_and_says_what_to_install(clean_scene, blender, monkeypatch):
    import bpy

    menus = importlib.import_module(f"{blender}.addon.blender.device_menu")
    opencl = importlib.import_module(f"{blender}.addon.core.opencl")  # the room the Blender layer imports from
    monkeypatch.setattr(opencl, "list_devices", list)
    menus.detected(refresh=True)
    try:
        layout = LayoutRecorder()
        bpy.types.VOLRAY_MT_devices.draw(SimpleNamespace(layout=layout), bpy.context)
        specs = [e[3] for e in layout.log if e[0] == "operator_property" and e[2] == "spec"]
        assert specs == ["", ""], "Automatic and Refresh only"
        text = " ".join(labels(layout.log))
        assert "no OpenCL platform found" in text and "pip install pocl-binary-distribution" in text
        assert all(len(t) <= 70 for t in labels(layout.log)), labels(layout.log)  # menus grow to fit, not forever
    finally:
        monkeypatch.undo()
        menus.detected(refresh=True)


def test_the_device_names_choose_their_own_device():
    from addon.core.opencl.devices import choose_device, device_menu_entries, list_devices

    for entry, device in zip(device_menu_entries(list_devices()), list_devices()):
        assert choose_device(entry["spec"]).device.name.strip() == device["name"]
    # a name inside another picks the whole name first; one CPU under two drivers reads differently
    twins = [{"name": "Intel(R) Xeon(R) CPU", "id": "0:0", "platform": "Intel(R) OpenCL", "type": "CPU",
              "compute_units": 2, "global_mem_bytes": 2**30},
             {"name": "pthread-Intel(R) Xeon(R) CPU", "id": "1:0", "platform": "Portable Computing Language",
              "type": "CPU", "compute_units": 2, "global_mem_bytes": 2**30}]
    entries = device_menu_entries(twins)
    assert [e["spec"] for e in entries] == ["Intel(R) Xeon(R) CPU", "pthread-Intel(R) Xeon(R) CPU"]
    assert entries[0]["label"] != entries[1]["label"] and "Portable Computing Language" in entries[1]["label"]


def test_evic_alone_gives_the_volume_its_box_in_the_table(clean_scene, npy_volume):
    import bpy

    obj = import_volume(bpy, npy_volume)
    assert bpy.ops.volray.evic() == {"FINISHED"}
    texts = labels(draw("VOLRAY_PT_results"))
    assert obj.name in texts and any(t.startswith("EVIC ") and "20x20x20 dense" in t for t in texts), texts


# ---------------------------------------------------------------------- the panel against the command line
#: Each option of ``volray render`` and the setting the sidebar draws for it.
CLI_TO_PANEL = {
    "variants": "use_delay", "size": "width", "step": "step", "ert": "ert_threshold", "brick": "brick",
    "tvs_test": "tvs_test", "layout": "layout_choice", "transfer": "transfer", "camera": "camera_source",
    "projection": "projection", "fov": "fov", "sequential": "sequential", "reference": "reference",
    "repeats": "repeats", "device": "device",
}
#: Options the sidebar does not draw, each of which docs/blender.md must explain.
CLI_ONLY = ("volumes", "grid", "raw_shape", "raw_dtype", "raw_endian", "raw_offset", "series", "resample", "channel",
            "frame", "out", "json", "help")


def _panel_props(clean_scene) -> set[str]:
    props = clean_scene.volray
    drawn = set()
    for source in ("ORBIT", "SCENE", "VIEW"):
        for projection in ("PERSPECTIVE", "ORTHOGRAPHIC"):
            props.camera_source, props.projection = source, projection
            for panel in ("VOLRAY_PT_render_settings", "VOLRAY_PT_transfer", "VOLRAY_PT_evic_options"):
                drawn |= {e[1] for e in draw(panel) if e[0] == "prop"}
    return drawn


def test_the_panel_offers_what_the_command_line_does(clean_scene, blender):
    """Every option of ``volray render`` and ``volray evic`` has a setting in the sidebar, or a line in
    docs/blender.md saying why it is command-line only (the import's options are the import dialog's)."""
    cli = importlib.import_module(f"{blender}.addon.core.cli")
    commands = cli.build_parser()._subparsers._group_actions[0].choices
    options = {a.dest for name in ("render", "evic") for a in commands[name]._actions}
    evic = {"intensities": "evic_intensities", "absolute": "evic_absolute", "wrap_rows": "evic_wrap_rows"}
    mapped = {**CLI_TO_PANEL, **evic}
    assert options - set(mapped) - set(CLI_ONLY) == set(), "a new command-line option needs a setting or a reason"
    drawn = _panel_props(clean_scene)
    missing = {o: p for o, p in mapped.items() if p not in drawn and p != "device"}
    assert missing == {}
    docs = (ROOT / "docs" / "blender.md").read_text(encoding="utf-8")
    for option in CLI_ONLY:
        if option not in ("volumes", "help"):
            assert f"`--{option.replace('_', '-')}`" in docs, f"docs/blender.md should say why --{option} is CLI-only"


def test_every_variant_has_a_toggle_in_the_grid(clean_scene, blender):
    settings = importlib.import_module(f"{blender}.addon.core.render.settings")
    drawn = [e[1] for e in draw("VOLRAY_PT_render_settings") if e[0] == "prop" and e[1].startswith("use_")]
    assert drawn == [f"use_{v.lower()}" for v in settings.CHOICES] and "use_delay" in drawn


def test_the_new_settings_reach_the_core(clean_scene, npy_volume):
    """TVS test, projection, field of view and distance, and the EVIC options change what the core does."""
    import bpy

    import_volume(bpy, npy_volume)
    props = clean_scene.volray
    props.width = props.height = 16
    props.use_bvr, props.use_fast, props.use_tvs = False, False, True
    props.repeats, props.sequential = 1, False
    props.tvs_test, props.projection, props.fov, props.orbit_distance = "VALUE", "ORTHOGRAPHIC", 45.0, 3.0
    assert bpy.ops.volray.render() == {"FINISHED"}
    import json

    results = json.loads(clean_scene.volray_results.json)
    assert results["settings"]["tvs_test"] == "value"
    camera = results["volumes"][0]["camera"]
    assert camera["projection"] == "orthographic" and camera["fov_deg"] == pytest.approx(45.0)
    props.evic_intensities, props.evic_absolute, props.evic_wrap_rows = "RAW", True, False
    assert bpy.ops.volray.evic() == {"FINISHED"}
    from addon.core.measure.evic import evic
    from addon.core.volumes.volume import Volume

    expected = evic(Volume(np.load(npy_volume)), intensities="raw", absolute=True, wrap_rows=False).value
    assert props.evic == pytest.approx(expected)
    assert expected != pytest.approx(evic(Volume(np.load(npy_volume))).value)
