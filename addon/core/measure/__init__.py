"""Measuring: EVIC, image error, the benchmark behind the speedup table, and what it writes.

``evic``, ``evic_sparse``  EVIC, the thesis's volume image complexity, in numpy (box and bricks)
``evic_counting``          what both share: the result, the exact mean, the units, the count
``evic_cl``                EVIC on the OpenCL device
``metrics``                image error against the reference (RMSE, PSNR, largest error)
``benchmark``              :func:`benchmark`: every variant timed, sequential and parallel, with its error
``tables``                 the results as the thesis's tables (Markdown, CSV)
``images``                 rendered images as files people look at (PNG)
"""

from .benchmark import BenchmarkConfig, benchmark, to_json
from .evic_cl import evic_on_device
from .tables import results_csv, results_markdown

__all__ = ["BenchmarkConfig", "benchmark", "evic_on_device", "results_csv", "results_markdown", "to_json"]
