"""The OpenCL device underneath the renderers and EVIC: finding drivers, choosing a device, and
building the kernels of ``kernels/`` once per (device, options).

``devices``          the platforms and devices, the choice among them, and what ``bench/drivers.py`` measured
                     best per CPU (``cpu_drivers.json``)
``programs``         the one kernel loader: sources, build options, the program cache, launches
``intel_cpu``        making Intel's CPU runtime visible to pyopencl where it is installed
"""

from .devices import NO_PLATFORM_HELP, choose_device, device_menu_entries, list_devices, short_device_name

__all__ = ["NO_PLATFORM_HELP", "choose_device", "device_menu_entries", "list_devices", "short_device_name"]
