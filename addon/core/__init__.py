"""The bpy-free core of Volray.

Everything here runs and tests with plain Python and numpy: volumes and their
readers, transfer functions, cameras, the OpenCL backend, EVIC, the float64
reference renderer, error metrics and benchmarks.  Heavy or optional modules
(pyopencl, openvdb, reader libraries) are imported where they are used.
"""
