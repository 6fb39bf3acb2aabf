"""The bpy-free core of Volray, in rooms named after the pipeline from a file to a measured image.

``volumes/``  from a file (or a generator) to voxels in memory: the dense box or the sparse atlas
``look/``     what a value looks like: transfer functions and the first look
``opencl/``   the device underneath: drivers, the kernel loader and its cache
``render/``   rays through the volumes: cameras, settings, the OpenCL renderers, AUTO, the float64 reference
``measure/``  EVIC, image error, the benchmark behind the speedup table, tables and PNGs
``errors``    the domain errors every room raises; ``cli`` the command line over all of them

A room imports only rooms before it in this list (``tests/test_rooms.py``), and each imports with plain
Python and numpy.  Heavy or optional modules (pyopencl, openvdb, the readers' libraries) are imported
where they are used.
"""
