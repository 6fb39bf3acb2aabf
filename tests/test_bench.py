"""Smoke test of the benchmark suite (``samples/bench.py --quick``): every part on tiny sizes.

Not a timing test: it checks that each part runs, writes its JSON and Markdown,
and that the numbers hang together (counters, fractions, Pareto front, the
README the report writes).  The whole run takes a few seconds; the VTK part
and the plots need ``.venv-bench`` and are skipped here when VTK or matplotlib
is missing, as they are in the main environment.
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("pyopencl", reason="the bench needs OpenCL (make setup)")


def _run(out: Path, *parts: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "samples" / "bench.py"), "--quick", "--out", str(out)]
    if parts:
        cmd += ["--only", ",".join(parts)]
    # A hang guard, not a timing: with cold kernel caches (a fresh clone builds every kernel for its own
    # path) the quick run took over 120 s on a 2-core AMD EPYC, where it takes about 60 s warm.
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900, check=False)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    (out / "README.md").write_text("# Results\n\nHand-written notes.\n", encoding="utf-8")
    parts = ["table1", "single", "sweep", "scaling", "limit", "leaveout", "delay", "drivers", "sparse", "engine", "report"]
    done = _run(out, *parts)
    assert done.returncode == 0, done.stdout + done.stderr
    return out


def test_every_part_writes_json(quick_run: Path):
    for part in ("table1", "single-worker", "sweep", "scaling", "limit", "leaveout", "delay", "drivers", "sparse", "bench"):
        data = json.loads((quick_run / f"{part}.json").read_text())
        assert data, part
    bench = json.loads((quick_run / "bench.json").read_text())
    assert {"table1", "sweep", "limit"} <= set(bench["parts"])


def test_delay_part_times_rbdv_and_every_threshold(quick_run: Path):
    d = json.loads((quick_run / "delay.json").read_text())
    assert d["thresholds"] and d["rows"]
    for row in d["rows"]:
        assert row["rbdv_s"] > 0 and [x["lanes_waiting"] for x in row["delay"]] == d["thresholds"]
        assert all(x["kernel_s"] > 0 and x["rbdv_over_delay"] > 0 for x in row["delay"])
    group = d["group"]  # the work-group vote, one ray per work-item
    assert group["shape"] == [8, 8] and group["rows"]
    assert all(x["kernel_s"] > 0 and [x["items_waiting"] for x in r["delay"]] == group["thresholds"]
               for r in group["rows"] for x in r["delay"])
    text = (quick_run / "delay.md").read_text()
    assert "RBDV / DELAY" in text and "Verdict:" in text and "vote over a work-group of 8x8" in text


def test_drivers_part_renders_one_lane_only_for_the_variants_the_choice_compares(quick_run: Path):
    from bench.drivers import CHOSEN_FOR, CHOSEN_ONLY_LANES

    d = json.loads((quick_run / "drivers.json").read_text())
    by_lanes: dict[int, set[str]] = {}
    for row in d["rows"]:
        by_lanes.setdefault(row["lanes"], set()).add(row["variant"])
    assert set(CHOSEN_ONLY_LANES) <= set(by_lanes) and any(n not in CHOSEN_ONLY_LANES for n in by_lanes)
    for lanes, variants in by_lanes.items():
        assert variants == (set(CHOSEN_FOR) if lanes in CHOSEN_ONLY_LANES else set(d["variants"])), lanes
    assert d["choice"]["cases"] > 0 and "1" in next(iter(d["choice"]["drivers"].values()))["geomean_s"]


def test_leaveout_switches_include_the_gradient_volume_macrocells_the_table_span_and_the_visible_box(quick_run: Path):
    d = json.loads((quick_run / "leaveout.json").read_text())
    for vol in d["switches"]:
        on = {r["on"]: r for r in vol["gradient_volume"]}
        assert on[True]["device_bytes"] > on[False]["device_bytes"] and "gradients" in on[True]["storage"]
        jumps = {r["on"]: r["bricks_skipped"] for r in vol["macrocells"]}
        assert jumps[True] <= jumps[False]  # fewer jumps, or none to make on --quick's tiny volumes
        span = vol["table_span"]
        variants = {r["variant"] for r in vol["macrocells"]}
        assert {(r["on"], r["variant"]) for r in span} == {(state, v) for state in (True, False) for v in variants}
        assert all(r["parallel_s"] > 0 for r in span)
        cut = {r["on"]: r for r in vol["visible_box"] if r["variant"] == "FAST"}
        assert cut[True]["rays_launched"] <= cut[False]["rays_launched"]  # the same or fewer rays, never more
    text = (quick_run / "leaveout.md").read_text()
    assert "| table span | on | FAST |" in text and "| table span | off | FAST |" in text
    assert "| visible box | on | FAST |" in text and "| visible box | off | FAST |" in text


def test_sparse_part_sets_both_layouts_side_by_side(quick_run: Path):
    d = json.loads((quick_run / "sparse.json").read_text())
    runs = d["runs"]
    assert {runs[k]["layout"] for k in ("sparse", "dense", "sparse_first_start")} == {"sparse", "dense"}
    assert runs["sparse"]["counters"]["bricks_stored"] == runs["sparse"]["stored_bricks"] > 0
    assert runs["dense"]["peak_rss_bytes"] >= runs["dense"]["baseline_rss_bytes"] > 0
    assert d["sparse_vs_dense_max_abs"] <= 1e-5, "the two layouts render the same first image"
    assert runs["sparse_read_by_leaf"]["read_info"]["method"].endswith("per 9^3 brick")
    assert runs["sparse_read_by_leaf"]["value_iterator"]["values"] > 0
    assert d["far"]["run"]["auto_layout"] == "sparse" and d["far"]["run"]["image_alpha_mean"] > 0
    assert d["layout_cost"]["ratio"] > 0
    text = (quick_run / "sparse.md").read_text()
    assert "| sparse |" in text and "| dense |" in text and "copyToArray per 128^3 cell" in text
    goals = json.loads((quick_run / "targets.json").read_text())
    names = [g["target"] for g in goals]
    assert "sparse: peak memory under 1.5 GB" in names and any("box grid renders" in n for n in names)


def test_engine_part_times_f12_and_both_viewport_frames(quick_run: Path):
    d = json.loads((quick_run / "engine.json").read_text())
    assert d["f12"]["first_s"] > 0 and d["f12"]["later_s"] > 0 and d["f12"]["size"] == [64, 36]
    assert d["viewport"]["coarse_size"] == [10, 8] and d["viewport"]["refined_s"] > 0
    goals = [g["target"] for g in json.loads((quick_run / "targets.json").read_text())]
    assert any(g.startswith("engine: F12") for g in goals) and any("viewport refined" in g for g in goals)


def test_table1_comes_from_benchmark(quick_run: Path):
    t1 = json.loads((quick_run / "table1.json").read_text())
    variants = {r["variant"] for r in t1["runs"]}
    assert variants == {"BVR", "ERT", "ESS", "TVS", "RBDV", "DELAY", "FAST", "AUTO"}
    for row in t1["runs"]:
        assert row["parallel_s"] > 0 and row["sequential_s"] > 0
        assert row["speedup"] == pytest.approx(row["sequential_s"] / row["parallel_s"])
    assert "cpu_utilisation" in t1["devices"]["sequential"]
    assert [a["volume"] for a in t1["auto_vs_best"]] == [v["name"] for v in t1["volumes"]]
    text = (quick_run / "table1.md").read_text()
    assert "Machine:" in text and "Device:" in text and "Settings:" in text and "| EVIC |" in text


def test_single_thread_worker_ran_with_one_thread(quick_run: Path):
    single = json.loads((quick_run / "single-worker.json").read_text())
    assert single["pocl_max_pthread_count"] == "1"
    assert single["rows"] and all(r["single_thread_s"] > 0 for r in single["rows"])


def test_sweep_pareto_and_error_split(quick_run: Path):
    sweep = json.loads((quick_run / "sweep.json").read_text())
    vol = sweep["volumes"][0]
    points = vol["points"]
    front = [points[i] for i in vol["pareto"]]
    assert front and [p["parallel_s"] for p in front] == sorted(p["parallel_s"] for p in front)
    assert all(b["rmse"] < a["rmse"] for a, b in itertools.pairwise(front))
    d = vol["decomposition"]
    assert d["samples"]["rmse"] > 0 and d["image_reconstruction"]["rmse"] > 0
    assert [i["step"] for i in d["integration"]] == [1.0]


def test_limit_fractions_use_samples_taken(quick_run: Path):
    """Each fraction divides the variant's samples taken per second by the fastest bare read's, both timed
    in the ladder's rounds; the variants take the samples Table 1 counted."""
    limit = json.loads((quick_run / "limit.json").read_text())
    t1 = {(r["volume"], r["variant"]): r for r in json.loads((quick_run / "table1.json").read_text())["runs"]}
    for vol in limit["volumes"]:
        assert vol["best"]["samples_per_s"] > 0 and vol["best"]["samples"] > 0
        ladder = vol["ladder"]
        # the limit is the fastest bare read of any packet shape, the variants' own (rung 0) among them
        reads = {(r["packet_rows"], r["reads"]): r["kernel_s"] for r in ladder["reads"]}
        own = [r for r in ladder["reads"] if r["variants_shape"]]
        assert len(own) == 1 and own[0]["packet_rows"] == ladder["packet_rows"]
        assert own[0]["kernel_s"] == ladder["stages"][0]["kernel_s"]
        assert ladder["limit_s"] == min(reads.values())
        assert reads[(ladder["limit_packet_rows"], ladder["limit_reads"])] == ladder["limit_s"]
        # with fused records the values alone are read too, at every shape
        fused = "-DGRADIENT_FUSED=1" in ladder["build_options"]
        assert own[0]["reads"] == ("records" if fused else "values")
        assert {n for n, src in reads if src == "values"} == {n for n, _ in reads}
        assert vol["limit_per_s"] == pytest.approx(ladder["samples"] / ladder["limit_s"])
        assert {f["variant"] for f in vol["fractions"]} == set(ladder["renders"])
        for f in vol["fractions"]:
            row = ladder["renders"][f["variant"]]
            assert row["samples_taken"] == t1[(f["volume"], f["variant"])]["samples_taken"]
            assert len(row["kernel_all_s"]) == ladder["rounds"]
            assert f["fraction_per_sample"] == pytest.approx(row["samples_taken"] / row["parallel_s"]
                                                             / vol["limit_per_s"])
    assert all(e["gb_per_s"] > 0 for e in limit["evic"])


def test_limit_kernel_counts_the_variants_samples(quick_run: Path):
    """sample_only.cl casts the same rays: its sample count equals BVR's samples_taken."""
    limit = json.loads((quick_run / "limit.json").read_text())
    t1 = {(r["volume"], r["variant"]): r for r in json.loads((quick_run / "table1.json").read_text())["runs"]}
    for vol in limit["volumes"]:
        for mode in vol["modes"]:
            assert mode["samples"] == t1[(vol["volume"], "BVR")]["samples_taken"], mode["lanes"]


def test_leaveout_switches(quick_run: Path):
    lo = json.loads((quick_run / "leaveout.json").read_text())
    sw = lo["switches"][0]
    on, off = (next(r for r in sw["footprint"] if r["on"] is state) for state in (True, False))
    assert on["rays_launched"] <= off["rays_launched"] == off["pixels"]
    small, big = (next(r for r in sw["compact_storage"] if r["on"] is state) for state in (True, False))
    assert small["device_bytes"] < big["device_bytes"]
    first, second = lo["reuse"][0]["renders"]
    assert first["uploads"] == 1 and second["uploads"] == 0
    assert lo["tf_change"][0]["render_after_edit"]["range_builds"] == 0


def test_the_readme_is_the_report_of_the_run(quick_run: Path):
    """README.md is written whole from the JSON: headline table first, nothing hand-written kept."""
    text = (quick_run / "README.md").read_text()
    assert text.startswith("# Volray benchmark results\n") and "Hand-written notes" not in text
    head = text.index("| | measured | how |")
    assert head < text.index("## This run") < text.index("Shape against the thesis")
    assert "PoCL on the CPU" in text
    again = _run(quick_run, "report")  # the same JSON, the same README (but the report's own wall time)

    def without_parts(t: str) -> str:
        return "\n".join(line for line in t.splitlines() if not line.startswith("- Parts:"))

    assert again.returncode == 0, again.stderr
    assert without_parts((quick_run / "README.md").read_text()) == without_parts(text)


def test_the_projects_readme_quotes_the_committed_runs_headline():
    """The README's table of headline numbers is the one the report makes of docs/results' JSON, so the
    numbers a newcomer reads are the last full run's, once."""
    from bench.report import load
    from bench.report_headline import headline_md

    results = ROOT / "docs" / "results"
    goals = json.loads((results / "targets.json").read_text())
    table = headline_md(load(results), goals, "docs/results/README.md")
    assert table and table in (ROOT / "README.md").read_text()
    assert headline_md(load(results), goals) in (results / "README.md").read_text()


@pytest.mark.skipif(importlib.util.find_spec("vtk") is None, reason="VTK lives in .venv-bench (make bench)")
def test_vtk_part(tmp_path: Path):
    """The vtk part is the compare code: VTK and every variant timed in one process, the images compared."""
    done = _run(tmp_path, "vtk")
    assert done.returncode == 0, done.stderr
    data = json.loads((tmp_path / "vtk.json").read_text())
    rows = data["rows"]
    assert rows and all(r["vtk_s"] > 0 and r["best_s"] > 0 and r["image_rmse"] >= 0 for r in rows)
    assert all(r["variants"]["FAST"]["alternated_with_vtk"] and len(r["vtk_all_s"]) == r["rounds"] for r in rows)
    assert data["summary"]["geomean_ratio"] > 0 and data["colour_space"].startswith("linear premultiplied")


def _ladder_volumes():
    from addon.core.volumes.volume import Volume
    from tests.volumes import shell

    z, y, x = np.mgrid[:24, :24, :24].astype(np.float64) / 23
    field = 0.5 + 0.25 * np.sin(7 * x + 1) * np.cos(5 * y) + 0.25 * np.sin(4 * z + 3 * x)
    return {"uint8, packed gradients": Volume((255 * field).astype(np.uint8), name="ladder-u8"),
            "int16, short4 gradients": Volume((-1000 + 4000 * field).astype(np.int16), name="ladder-i16"),
            "int16, fused short4 records": Volume((-1000 + 4000 * field).astype(np.int16), name="ladder-i16"),
            "float32 shell, float4 gradients": shell(24)}


@pytest.mark.parametrize("case", list(_ladder_volumes()))
def test_stage_ladder_top_rung_is_bvr(case: str):
    """The ladder's last rung does BVR's work: BVR's image and BVR's samples, so the rungs below it
    measure parts of what the variants really do."""
    from addon.core.opencl.devices import choose_device
    from addon.core.render.camera import Camera
    from addon.core.render.renderer import Renderer
    from addon.core.render.settings import RenderSettings
    from bench.limit import STAGES, stage_ladder
    from tests.volumes import TF

    volume = _ladder_volumes()[case]
    fused = "fused" in case
    renderer = Renderer(choose_device().device, compact_storage=True, fused_records=fused)
    camera, settings = Camera.orbit_volume(volume, 35.0, 25.0), RenderSettings(width=48, height=40, step=0.5)
    bvr = renderer.render(volume, TF, camera, settings, "BVR")
    ladder = stage_ladder(renderer, volume, TF, camera, settings, renderer.lanes, rounds=1)
    assert [r["adds"] for r in ladder["stages"]] == list(STAGES)
    assert ladder["samples"] == bvr.counters["samples_taken"] > 0
    assert ladder["gradient"]["type"] == bvr.storage["gradient"]["type"]
    assert np.abs(ladder["image"] - bvr.image).max() <= 1e-6
    assert np.abs(bvr.image[..., 3]).max() > 0.1  # something was seen
    assert all(v >= 0 for v in ladder["costs_ns"].values())
    # the bare read at every packet shape that divides the lanes, the variants' own among them
    shapes = {r["packet_rows"] for r in ladder["reads"]}
    assert ladder["packet_rows"] == renderer.packet_rows in shapes
    assert shapes == {n for n in (1, 2, 4) if renderer.lanes > 1 and renderer.lanes % n == 0} | {ladder["packet_rows"]}
    # fused records: the variants' bare read loads the records, and the values alone are read at every shape
    assert ("-DGRADIENT_FUSED=1" in ladder["build_options"]) == fused == bvr.storage["gradient"]["fused"]
    sources = {(r["packet_rows"], r["reads"]) for r in ladder["reads"]}
    assert sources == {(n, "values") for n in shapes} | ({(ladder["packet_rows"], "records")} if fused else set())


def test_the_cell_gradient_rung_reads_no_gradient_and_says_what_that_changes():
    """The ladder's extra rung shades with the trilinear interpolant's own gradient: on a linear field,
    away from the faces, that is the central differences' gradient, so the image is BVR's; on a curved
    shell it is not, and the rung's error against BVR's image says so."""
    from addon.core.look.transfer import TransferFunction
    from addon.core.opencl.devices import choose_device
    from addon.core.render.camera import Camera
    from addon.core.render.renderer import Renderer
    from addon.core.render.settings import RenderSettings
    from addon.core.volumes.volume import Volume
    from bench.limit import stage_ladder
    from tests.volumes import TF, shell

    n = 24
    ramp = np.broadcast_to(np.arange(n, dtype=np.float32) / (n - 1), (n, n, n)).copy()  # v = x / (n - 1)
    # visible only between 0.3 and 0.7: every sample with depth lies two voxels or more inside the x faces,
    # where central differences of a linear field are its slope
    middle = TransferFunction(points=((0.0, 1, 1, 1, 0), (0.3, 1, 1, 1, 0), (0.35, 1.0, 0.6, 0.3, 0.4),
                                      (0.65, 1.0, 0.6, 0.3, 0.4), (0.7, 1, 1, 1, 0), (1.0, 1, 1, 1, 0)))
    renderer = Renderer(choose_device().device, compact_storage=True)
    settings = RenderSettings(width=40, height=32, step=0.5)
    for volume, tf, same in ((Volume(ramp, name="ramp"), middle, True), (shell(24), TF, False)):
        camera = Camera.orbit_volume(volume, 35.0, 25.0)
        ladder = stage_ladder(renderer, volume, tf, camera, settings, renderer.lanes, rounds=1)
        cell = ladder["cell_gradient"]
        assert "-DGRADIENT_CELL=1" in cell["build_options"] and "-DGRADIENT_VOLUME=0" in cell["build_options"]
        assert cell["ns_per_sample"] > 0 and cell["speedup"] > 0 and cell["cap"] > 0
        assert np.abs(ladder["image"][..., 3]).max() > 0.1  # something was seen and lit
        # the same opacity either way: only the lighting moves
        assert np.abs(cell["image"][..., 3] - ladder["image"][..., 3]).max() <= 1e-6
        if same:
            assert cell["error"]["max_abs_error"] <= 1e-5
        else:
            assert cell["error"]["rmse"] > 1e-3


def test_cap_follows_the_share_shaded():
    from bench.limit import cap

    costs = {"read": 8.0, "classify": 2.0, "gradient": 10.0, "lighting": 6.0}
    assert cap(costs, 10, 10) == pytest.approx(8 / 26)      # BVR: every sample shaded
    assert cap(costs, 10, 0) == pytest.approx(8 / 10)       # nothing shaded: read and classify only
    assert cap(costs, 10, 0) > cap(costs, 10, 3) > cap(costs, 10, 10)
    assert cap(None, 10, 10) is None and cap(costs, 0, 0) is None
    # the limit is a faster read at another packet shape: the cap is measured against it
    assert cap({**costs, "fastest_read": 6.0}, 10, 10) == pytest.approx(6 / 26)


def test_limit_part_measures_the_stage_ladder(quick_run: Path):
    from bench.limit import cap

    limit = json.loads((quick_run / "limit.json").read_text())
    t1 = {(r["volume"], r["variant"]): r for r in json.loads((quick_run / "table1.json").read_text())["runs"]}
    for vol in limit["volumes"]:
        ladder = vol["ladder"]
        assert ladder["samples"] == t1[(vol["volume"], "BVR")]["samples_taken"]
        assert ladder["lanes"] == limit["devices"]["parallel"]["lanes"]  # the variants' lanes
        for f in vol["fractions"]:
            assert f["cap"] == pytest.approx(cap(ladder["costs_ns"], f["samples_taken"], f["samples_shaded"]))
        cell = ladder["cell_gradient"]  # what the gradient's reads cost, and what leaving them out does
        assert "-DGRADIENT_CELL=1" in cell["build_options"] and cell["kernel_s"] > 0 and "image" not in cell
        assert cell["cap"] == pytest.approx(ladder["limit_s"] / cell["kernel_s"])
        assert cell["error"]["rmse"] > 0
    md = (quick_run / "limit.md").read_text()
    assert "the stage ladder" in md and "| cap | of cap |" in md
    assert "What the gradient's reads cost" in md and "| with its own gradient ns |" in md
    columns, rows = limit["devices"]["parallel"]["packet"]  # the shape the variants and the ladder ran
    assert f"Packets of {columns}x{rows} pixels: " in md
    if columns * rows > 1:  # packets: the bare read was timed at every shape, and the limit is the fastest
        assert "The limit is the fastest bare read" in md
    targets = json.loads((quick_run / "targets.json").read_text())
    missed = [t for t in targets if "trilinear limit" in t["target"] and not t["met"]]
    assert all("caps it at" in t["detail"] for t in missed)


CELL_GRADIENT_SOURCE = """
#include "lanes.h"
__kernel void cell(__global const VOXEL_T *vol, const Params P_in, __global const float *p, __global float *g)
{
    const Params PP = P_in;
    Grid G = grid_init(vol, 0, 0);
    int at = get_global_id(0) * LANES;
    uvf x, y, z, gx, gy, gz;
    for (int l = 0; l < LANES; ++l) { x.a[l] = p[3 * (at + l)]; y.a[l] = p[3 * (at + l) + 1]; z.a[l] = p[3 * (at + l) + 2]; }
    sample_packet(&G, &PP, x.v, y.v, z.v);
    gradient_packet(&G, &PP, x.v, y.v, z.v, &gx.v, &gy.v, &gz.v);
    for (int l = 0; l < LANES; ++l) { g[3 * (at + l)] = gx.a[l]; g[3 * (at + l) + 1] = gy.a[l]; g[3 * (at + l) + 2] = gz.a[l]; }
}
"""


def _interpolant_gradient(data: np.ndarray, points: np.ndarray, spacing: np.ndarray) -> np.ndarray:
    """float64: the gradient of the clamp-to-edge trilinear interpolant of ``data`` ([z, y, x]) at index points
    (x, y, z), per smallest voxel in world space (0 along an axis where the point lies outside the centres)."""
    n = np.array(data.shape[::-1])
    q = np.clip(points, 0, n - 1)
    i = np.floor(q).astype(int)
    w = q - i
    out = np.zeros_like(points)
    for axis in range(3):
        total = np.zeros(len(points))
        for corner in range(8):
            bits = [(corner >> a) & 1 for a in range(3)]
            idx = np.minimum(i + np.array(bits), n - 1)  # the clamp: at the last centre the cell is flat
            value = data[idx[:, 2], idx[:, 1], idx[:, 0]].astype(np.float64)
            weight = np.ones(len(points))
            for a in range(3):
                weight *= (1 if bits[a] else -1) if a == axis else np.where(bits[a], w[:, a], 1 - w[:, a])
            total += weight * value
        inside = (points[:, axis] >= 0) & (points[:, axis] <= n[axis] - 1)
        out[:, axis] = np.where(inside, total * spacing.min() / spacing[axis], 0.0)
    return out


@pytest.mark.parametrize("lanes", [1, 8])
def test_the_cell_gradient_is_the_interpolants_own(lanes):
    """dense.h's GRADIENT_CELL against a float64 model of the trilinear interpolant's derivative, at points
    all over the box and beyond its outer voxel centres, on anisotropic voxels."""
    from addon.core.opencl.devices import choose_device, import_pyopencl
    from addon.core.opencl.programs import KERNEL_DIR
    from addon.core.render.renderer import PARAMS_DTYPE

    cl = import_pyopencl()
    rng = np.random.default_rng(5)
    data = rng.random((7, 9, 11)).astype(np.float32)  # [z, y, x]
    spacing = np.array([1.0, 0.5, 2.0])
    points = rng.uniform(-0.5, np.array(data.shape[::-1]) - 0.5, (4096, 3))  # the box, faces to faces
    points = np.concatenate([[[0, 0, 0], [10, 8, 6], [9.999, 7.5, 5.25], [-0.4, 8.4, 3]], points])
    points = points[: len(points) - len(points) % 8].astype(np.float32)
    params = np.zeros((), PARAMS_DTYPE)
    params["dims"] = (*data.shape[::-1], 0)
    params["spacing"] = (*spacing, spacing.min())
    params["misc"] = (0.0, 0.0, 1.0, 0.0)
    context = cl.Context([choose_device().device])
    queue = cl.CommandQueue(context)
    options = [f"-DLANES={lanes}", "-DGRADIENT_CELL=1", "-DVOXEL_T=float", "-DVOXEL_FLOAT=1", "-I", str(KERNEL_DIR)]
    program = cl.Program(context, CELL_GRADIENT_SOURCE).build(options=options)
    mf = cl.mem_flags
    vol = cl.Buffer(context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=data)
    pts = cl.Buffer(context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=points)
    got = np.empty_like(points)
    out = cl.Buffer(context, mf.WRITE_ONLY, got.nbytes)
    program.cell(queue, (len(points) // lanes,), None, vol, params, pts, out)
    cl.enqueue_copy(queue, got, out)
    queue.finish()
    exact = _interpolant_gradient(data, points.astype(np.float64), spacing)
    assert np.abs(got - exact).max() <= 1e-5, np.abs(got - exact).max(axis=1).argmax()
    assert np.abs(exact).max() > 0.5  # a gradient with size, on every axis
    assert (np.abs(exact) > 0.1).any(axis=0).all()
