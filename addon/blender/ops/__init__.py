"""Operators: each reads properties, calls one core function and reports.

One module per operator; ``CLASSES`` lists them in registration order.
"""

from .benchmark import VOLRAY_OT_benchmark
from .device_info import VOLRAY_OT_device_info
from .evic import VOLRAY_OT_evic
from .export_table import VOLRAY_OT_export_table
from .import_volume import VOLRAY_OT_import_volume
from .preview import VOLRAY_OT_preview
from .ramp_fit_window import VOLRAY_OT_ramp_fit_window
from .ramp_from_preset import VOLRAY_OT_ramp_from_preset
from .render import VOLRAY_OT_render
from .set_device import VOLRAY_OT_set_device
from .show_image import VOLRAY_OT_show_image

CLASSES = (VOLRAY_OT_device_info, VOLRAY_OT_import_volume, VOLRAY_OT_evic, VOLRAY_OT_render,
           VOLRAY_OT_benchmark, VOLRAY_OT_preview, VOLRAY_OT_show_image, VOLRAY_OT_export_table,
           VOLRAY_OT_ramp_from_preset, VOLRAY_OT_ramp_fit_window, VOLRAY_OT_set_device)
