"""OpenCL backend: devices, the kernel loader, and the renderer that drives the variants."""
