"""Sizes and repeats of each part: the full run of ``make bench`` and the smoke test's ``--quick``.

The full plan is sized for 30 minutes on a 2-core machine under PoCL
(``docs/benchmarks.md`` has the arithmetic); every reduction against the issue
is listed in :attr:`Plan.reductions` and printed with the results.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass
class Plan:
    """What each part measures."""

    quick: bool = False
    # table1
    size: int = 512
    step: float = 0.5
    table_volumes: tuple[str, ...] = ("engine_ct", "abdomen_ct", "metal_plate", "engine_like", "abdomen_like")
    sample_n: int = 128
    repeats_real: int = 3
    repeats_sample: int = 1
    single_volumes: tuple[str, ...] = ("engine_ct", "abdomen_ct")
    # sweep
    sweep_size: int = 96
    sweep_volumes: tuple[str, ...] = ("engine_ct", "abdomen_ct", "marschner_lobb")
    marschner_n: int = 41
    sweep_steps: tuple[float, ...] = (2.0, 1.0, 0.5, 0.25, 0.125)
    sweep_thresholds: tuple[float, ...] = (0.9, 0.95, 0.98, 0.99, 0.995, 0.999)
    sweep_repeats: int = 3
    # scaling
    volume_sizes: tuple[int, ...] = (64, 128, 256, 512)
    volume_image: int = 128
    image_sizes: tuple[int, ...] = (128, 256, 512, 1024)
    image_caps: dict = field(default_factory=lambda: {"BVR": 512})
    occupancy_image: int = 256
    scaling_repeats: int = 3
    # limit and leaveout
    limit_lanes: tuple[int, ...] = (1, 4, 8)
    limit_repeats: int = 5
    leaveout_variants: tuple[str, ...] = ("FAST", "TVS")
    leaveout_repeats: int = 3
    # peers and import
    import_n: int = 256
    import_repeats: int = 3
    cycles_volumes: tuple[str, ...] = ("engine_ct",)
    cycles_size: int = 512
    cycles_samples: int = 16
    cycles_repeats: int = 1
    vtk_repeats: int = 7  # rounds of the alternation (VTK, FAST, AUTO), and of each other variant: VTK is bimodal
    # sparse
    sparse_edge: int = 1024
    sparse_voxels: float = 20e6
    sparse_size: int = 512
    sparse_repeats: int = 5
    sparse_far_edge: int = 4096
    sparse_rounds: int = 7
    # engine
    engine_size: tuple[int, int] = (1920, 1080)
    viewport_size: tuple[int, int] = (800, 600)
    engine_repeats: int = 3
    reductions: list[str] = field(default_factory=list)

    def describe(self, part: str) -> dict:
        """The plan as JSON, with the reductions, for the part's results file."""
        return {"part": part, **asdict(self)}


def full() -> Plan:
    """The ``make bench`` plan."""
    plan = Plan()
    plan.reductions = [
        (f"Table 1: the real CTs take the median of {plan.repeats_real} kernel runs per measurement, the three "
        f"generated samples {plan.repeats_sample} run (no median), all at {plan.size}x{plan.size}, step "
        f"{plan.step}; the samples are generated at {plan.sample_n}^3 (abdomen-like {plan.sample_n}x{plan.sample_n}"
        f"x{round(plan.sample_n * 86 / 512)}), not the thesis's 512^3, to fit the time budget"),
        f"error sweep: {plan.sweep_size}x{plan.sweep_size} images, because the float64 reference is numpy",
        (f"volume-size scaling at a {plan.volume_image}x{plan.volume_image} image; image-size scaling runs BVR "
        f"only up to {plan.image_caps['BVR']}^2 (FAST to {max(plan.image_sizes)}^2)"),
        (f"Cycles: {', '.join(plan.cycles_volumes)} only, one timed render (no warm-up; it includes the scene sync), "
         "with the ray-marching volume integrator (the default null scattering was about 7x slower at 128x128)"),
        "ESS against occupancy: ESS and FAST only (BVR's time does not depend on the transfer function's onset)",
    ]
    return plan


def quick() -> Plan:
    """Tiny sizes: the whole pipeline in seconds (tests/test_bench.py)."""
    return Plan(quick=True, size=32, table_volumes=("metal_plate", "engine_like"), sample_n=16, repeats_real=1,
                repeats_sample=1, single_volumes=("engine_like",), sweep_size=16, sweep_volumes=("marschner_lobb",),
                marschner_n=9, sweep_steps=(1.0, 0.5), sweep_thresholds=(0.9,), sweep_repeats=1,
                volume_sizes=(16, 24), volume_image=16, image_sizes=(16, 32), image_caps={"BVR": 16},
                occupancy_image=16, scaling_repeats=1, limit_lanes=(1, 8), limit_repeats=1,
                leaveout_variants=("FAST",), leaveout_repeats=1, import_n=16, import_repeats=1,
                cycles_volumes=("engine_like",), cycles_size=16, cycles_samples=1, cycles_repeats=1,
                vtk_repeats=1, sparse_edge=160, sparse_voxels=2e5, sparse_size=32, sparse_repeats=1,
                sparse_far_edge=512, sparse_rounds=1, engine_size=(64, 36), viewport_size=(40, 30), engine_repeats=1,
                reductions=["--quick: tiny sizes, one run each; the numbers mean nothing"])
