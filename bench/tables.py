"""Part "table1": the thesis's Table 1 and Table 2 through the one :func:`addon.core.measure.benchmark.benchmark`.

Each volume is measured by its own ``benchmark()`` call (so the real CTs can
take more repeats than the samples) and the results are merged into one
object of the documented format (``docs/results-format.md``), which
``addon.core.measure.tables`` turns into the thesis's layout.  This module adds what
the suite reports beside it: AUTO against the best variant, the shape of the
results against the thesis, and an optional single-threaded baseline.
"""

from __future__ import annotations

import statistics

from addon.core.measure.benchmark import BenchmarkConfig, benchmark, to_json
from addon.core.render.settings import CHOICES, VARIANTS, RenderSettings

from .volumes import BenchVolume

#: The thesis's Table 1 (GTX 680 against one i7-2600 thread): variant -> volume -> (CPU s, GPU s, speedup).
THESIS_TABLE1 = {
    "BVR": {"Engine Block": (8.0, 0.19, 42.1), "Metal Plate": (7.8, 0.18, 43.8), "Abdomen": (3.0, 0.07, 43.0)},
    "ERT": {"Engine Block": (4.4, 0.17, 25.9), "Metal Plate": (5.3, 0.15, 35.6), "Abdomen": (2.8, 0.08, 35.0)},
    "ESS": {"Engine Block": (2.2, 0.11, 20.0), "Metal Plate": (2.4, 0.11, 21.8), "Abdomen": (0.9, 0.03, 30.0)},
    "TVS": {"Engine Block": (2.8, 0.16, 17.5), "Metal Plate": (3.0, 0.12, 25.0), "Abdomen": (1.2, 0.05, 24.0)},
}
#: Thesis EVIC and Table 2 (RBDV against TVS speedup ratio; only the engine's is given as 1.14).
THESIS_EVIC = {"Engine Block": 21.3, "Abdomen": 16.6, "Metal Plate": 8.2}
THESIS_RBDV_RATIO = {"Engine Block": 1.14, "Metal Plate": 1.0, "Abdomen": 1.0}


def run_table1(volumes: list[BenchVolume], settings: RenderSettings, repeats: dict[str, int],
               warmup: int = 0, device: str | None = None, log=print) -> dict:
    """Every variant and AUTO on every volume, sequential and parallel, merged into one results object.

    Parameters
    ----------
    repeats : dict
        Timed runs per measurement by volume kind (``"real"``, ``"sample"``).
    warmup : int
        Untimed runs first; 0 is enough because the times are kernel times from
        profiling events, which exclude kernel builds and uploads.
    """
    merged: dict | None = None
    cpu = []
    for bv in volumes:
        n = repeats.get(bv.kind, 1)
        config = BenchmarkConfig(variants=list(CHOICES), settings=settings, repeats=n, warmup=warmup,
                                 sequential=True, device=device)
        log(f"  table1: {bv.name} {list(bv.volume.data.shape)} {bv.volume.data.dtype}, {n} repeat(s)")
        result = to_json(benchmark([bv.volume], config))
        seq = result["devices"].get("sequential", {})
        entry = result["volumes"][0]
        entry.update(kind=bv.kind, source=bv.source, repeats=n, sequential_cpu_utilisation=seq.get("cpu_utilisation"))
        if seq.get("cpu_utilisation") is not None:
            cpu.append(seq["cpu_utilisation"])
        if merged is None:
            merged = result
            merged["notes"] = []
        else:
            merged["volumes"] += result["volumes"]
            merged["runs"] += result["runs"]
            merged["complete"] = merged["complete"] and result["complete"]
    if merged is None:
        raise ValueError("no volume to measure")
    kinds = sorted({bv.kind for bv in volumes})
    merged["settings"]["repeats"] = ", ".join(f"{repeats.get(k, 1)} ({k} volumes)" for k in kinds)
    if cpu:
        used = statistics.median(cpu)
        seq = merged["devices"]["sequential"]
        seq["cpu_utilisation"] = used
        seq["notes"] = [n for n in seq.get("notes", []) if "kept" not in n]
        if used > 1.25:
            note = (f"the sequential sub-device kept {used:.2f} CPUs busy (median over volumes): PoCL does not "
                    "confine a one-compute-unit sub-device to one thread, so the speedups understate the true ones")
            seq["notes"].append(note)
            merged["notes"].append(note)
    return merged


def auto_paired(volume, settings: RenderSettings, best: str, device: str | None = None, pairs: int = 7) -> dict:
    """AUTO and the best variant timed in alternation on the parallel device.

    Table 1 times each variant in its own block, seconds apart, so drift on a
    shared machine lands between them; alternating the two, pair by pair, puts
    the same drift on both.  The ratio is the median of the per-pair ratios.
    """
    from addon.core.look.first_look import preset_for
    from addon.core.render.camera import Camera
    from addon.core.render.pool import parallel_renderer

    renderer, _ = parallel_renderer(device)
    tf, camera = preset_for(volume), Camera.orbit_volume(volume)
    for variant in (best, "AUTO"):  # builds and uploads out of the way
        renderer.render(volume, tf, camera, settings, variant)
    best_s, auto_s = [], []
    for _ in range(pairs):
        best_s.append(renderer.render(volume, tf, camera, settings, best).kernel_s)
        auto_s.append(renderer.render(volume, tf, camera, settings, "AUTO").kernel_s)
    ratios = [a / b for a, b in zip(auto_s, best_s) if b > 0]
    return {"pairs": pairs, "best_s": statistics.median(best_s), "auto_s": statistics.median(auto_s),
            "ratio": statistics.median(ratios)}


def auto_vs_best(results: dict) -> list[dict]:
    """Per volume: AUTO's parallel time against the fastest of the variants, and AUTO's choice."""
    out = []
    for vol in results["volumes"]:
        rows = {r["variant"]: r for r in results["runs"] if r["volume"] == vol["name"]}
        timed = {v: rows[v]["parallel_s"] for v in VARIANTS if v in rows and rows[v]["parallel_s"]}
        if not timed or "AUTO" not in rows:
            continue
        best = min(timed, key=timed.get)
        auto = rows["AUTO"]
        ratio = auto["parallel_s"] / timed[best]
        choice = auto.get("auto") or {}
        out.append({"volume": vol["name"], "best_variant": best, "best_s": timed[best], "auto_s": auto["parallel_s"],
                    "ratio": ratio, "within_10_percent": ratio <= 1.10, "auto_variant": choice.get("variant"),
                    "auto_brick": choice.get("brick"), "reasons": choice.get("reasons", []),
                    "measured": choice.get("measured", {})})
    return out


def shape(results: dict) -> dict:
    """What the comparison with the thesis rests on: ranking, speedup against EVIC, RBDV/TVS ratio."""
    evic = {v["name"]: v["evic"] for v in results["volumes"]}
    per_volume = {}
    for name, value in evic.items():
        rows = {r["variant"]: r for r in results["runs"] if r["volume"] == name and r["variant"] in VARIANTS}
        ranking = sorted((v for v in rows if rows[v]["parallel_s"]), key=lambda v: rows[v]["parallel_s"])
        thesis_ranking = [v for v in ranking if v in THESIS_TABLE1 or v == "RBDV"]
        tvs, rbdv = rows.get("TVS"), rows.get("RBDV")
        ratio = (tvs["parallel_s"] / rbdv["parallel_s"]) if tvs and rbdv and rbdv["parallel_s"] else None
        per_volume[name] = {"evic": value, "ranking": ranking, "thesis_variants_ranking": thesis_ranking,
                            "fastest": ranking[0] if ranking else None, "tvs_over_rbdv": ratio,
                            "speedup": {v: rows[v]["speedup"] for v in rows}}
    by_evic = sorted(evic, key=evic.get)
    trend = {}
    for variant in VARIANTS:
        pairs = [(evic[n], per_volume[n]["speedup"].get(variant)) for n in by_evic]
        pairs = [(e, s) for e, s in pairs if s]
        trend[variant] = {"evic": [e for e, _ in pairs], "speedup": [s for _, s in pairs],
                          "rank_correlation": _spearman([e for e, _ in pairs], [s for _, s in pairs])}
    return {"per_volume": per_volume, "evic_order": by_evic, "speedup_vs_evic": trend}


def _spearman(x: list[float], y: list[float]) -> float | None:
    """Rank correlation (no ties expected among a handful of volumes); None below three points."""
    if len(x) < 3:
        return None
    rx = {v: i for i, v in enumerate(sorted(x))}
    ry = {v: i for i, v in enumerate(sorted(y))}
    n = len(x)
    d2 = sum((rx[a] - ry[b]) ** 2 for a, b in zip(x, y, strict=True))
    return 1.0 - 6.0 * d2 / (n * (n * n - 1))


def single_thread_rows(volumes: list[BenchVolume], settings: RenderSettings, repeats: int = 1,
                       device: str | None = None) -> list[dict]:
    """The sequential renderer's kernel seconds per variant, for a process run with one PoCL thread.

    Meant for a subprocess started with ``POCL_MAX_PTHREAD_COUNT=1``: then the
    one-compute-unit sub-device really is one thread, which the issue's baseline
    (the same sub-device in a normal process) is not on PoCL.
    """
    from addon.core.look.first_look import preset_for
    from addon.core.render.camera import Camera
    from addon.core.render.pool import sequential_renderer

    renderer, _info = sequential_renderer(device)
    rows = []
    if renderer is None:
        return rows
    for bv in volumes:
        vol = bv.volume
        tf, cam = preset_for(vol), Camera.orbit_volume(vol)
        for variant in CHOICES:
            times = [renderer.render(vol, tf, cam, settings, variant).kernel_s for _ in range(repeats)]
            rows.append({"volume": vol.name, "variant": variant, "single_thread_s": statistics.median(times)})
    return rows
