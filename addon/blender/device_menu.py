"""The device dropdown: "Automatic" first, then the OpenCL devices this Blender detected.

The choice is stored as text (``scene.volray.device``, the preferences' default device), which
scripts may also set to ``cpu``, ``gpu``, ``P:D`` or part of a name; the dropdown writes a
device's full name (``P:D`` where two share one).  Devices are listed once per session, on the
first opening of the menu (listing loads OpenCL's drivers, too slow for every redraw), and again
on "Refresh".
"""

from __future__ import annotations

import bpy

#: Detected devices as ``device_menu_entries`` gives them; None until the menu first opens.
_ENTRIES: list[dict] | None = None
#: Why listing failed (no OpenCL platform, no pyopencl), shown in the menu.
_ERROR = ""


def detected(refresh: bool = False) -> list[dict]:
    """The dropdown's device entries, listed on first use (or when ``refresh``)."""
    global _ENTRIES, _ERROR
    if _ENTRIES is None or refresh:
        from ..core.opencl import NO_PLATFORM_HELP, device_menu_entries, list_devices

        try:
            devices = list_devices()
            _ENTRIES, _ERROR = device_menu_entries(devices), ("" if devices else NO_PLATFORM_HELP)
        except Exception as exc:  # noqa: BLE001 - shown in the menu; rendering reports it again
            _ENTRIES, _ERROR = [], str(exc)
    return _ENTRIES


def device_label(spec: str) -> str:
    """What the dropdown button shows for a stored ``spec``: "Automatic", a short name, or the text."""
    if not spec:
        return "Automatic"
    for entry in _ENTRIES or ():
        if entry["spec"] == spec:
            return entry["label"]
    from ..core.opencl import short_device_name

    return short_device_name(spec)  # not listed yet this session (a reopened file), or typed by a script


def _draw_entries(layout, target: str) -> None:
    op = layout.operator("volray.set_device", text="Automatic", icon="AUTO")
    op.spec, op.target = "", target
    entries = detected()
    if entries:
        layout.separator()
    for entry in entries:
        op = layout.operator("volray.set_device", text=entry["label"], icon="MEMORY")
        op.spec, op.target = entry["spec"], target
    if _ERROR:  # a menu line is short: the message in pieces, the fix included
        first, _, rest = _ERROR.partition(": ")
        layout.label(text=first, icon="ERROR")
        for i, piece in enumerate(rest.split(", or ")):
            layout.label(text=piece if i == 0 else f"or {piece}")
    layout.separator()
    op = layout.operator("volray.set_device", text="Refresh", icon="FILE_REFRESH")
    op.spec, op.target, op.refresh = "", target, True


class VOLRAY_MT_devices(bpy.types.Menu):
    """The scene's OpenCL device"""

    bl_label = "Device"
    bl_idname = "VOLRAY_MT_devices"

    def draw(self, context):
        _draw_entries(self.layout, "SCENE")


class VOLRAY_MT_default_devices(bpy.types.Menu):
    """The preferences' default OpenCL device"""

    bl_label = "Default Device"
    bl_idname = "VOLRAY_MT_default_devices"

    def draw(self, context):
        _draw_entries(self.layout, "PREFERENCES")


def draw_device(layout, owner, menu: str, text: str = "Device") -> None:
    """A labelled dropdown showing ``owner.device`` (label and button split like a property's)."""
    split = layout.split(factor=0.4 if layout.use_property_split else 0.3)
    left = split.row()
    left.alignment = "RIGHT" if layout.use_property_split else "LEFT"
    left.label(text=text)
    split.menu(menu, text=device_label(owner.device), icon="MEMORY")


CLASSES = (VOLRAY_MT_devices, VOLRAY_MT_default_devices)
