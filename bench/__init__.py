"""The benchmark suite behind ``make bench`` (``samples/bench.py``, ``docs/benchmarks.md``).

bpy-free measurement code; optional libraries are imported inside functions:

* :mod:`.config`   sizes and repeats of the full run and of ``--quick``
* :mod:`.parts`    one function per part, returning its JSON object
* :mod:`.tables`   Table 1/2 through :func:`addon.core.measure.benchmark.benchmark`, AUTO against the best, shape
* :mod:`.sweep`    error against run time, Pareto front, Marschner-Lobb error split
* :mod:`.scaling`  volume size, image size, occupancy
* :mod:`.limit`    ``kernels/sample_only.cl``: the trilinear limit and each variant's fraction of it
* :mod:`.leaveout` footprint, compact storage, buffer reuse, transfer-function change
* :mod:`.peers_vtk` VTK's fixed-point ray caster (``.venv-bench`` only)
* :mod:`.peers_cycles` Cycles and the import path (bpy)
* :mod:`.report`, :mod:`.report_tables`, :mod:`.report_peers`, :mod:`.shape_text`, :mod:`.plots`  the output
"""
