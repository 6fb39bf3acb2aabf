"""The Blender layer, headless: every operator on a small volume, errors that change nothing, panels."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = pytest.mark.blender


@pytest.fixture
def npy_volume(tmp_path):
    """A small shell saved as .npy: the quickest file every reader path accepts."""
    n = 24
    z, y, x = np.mgrid[:n, :n, :n]
    r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2)
    data = (np.clip(1 - np.abs(r - 8) / 2, 0, 1) * 200).astype(np.uint8)
    path = tmp_path / "shell.npy"
    np.save(path, data)
    return path


def scene_state(bpy):
    """What a failed operator must leave unchanged."""
    return (len(bpy.data.objects), len(bpy.data.volumes), len(bpy.data.images),
            len(bpy.context.scene.volray_results.runs))


def import_volume(bpy, path, **kwargs):
    assert bpy.ops.volray.import_volume(filepath=str(path), **kwargs) == {"FINISHED"}
    return bpy.context.active_object


def test_import_render_evic_export(clean_scene, npy_volume, tmp_path):
    import bpy

    obj = import_volume(bpy, npy_volume)
    assert obj.type == "VOLUME" and obj["volray_vdb"].endswith(".vdb")
    props = clean_scene.volray
    props.width, props.height = 32, 24
    assert bpy.ops.volray.evic() == {"FINISHED"}
    assert props.evic > 0 and props.evic_volume == obj.name

    assert bpy.ops.volray.render() == {"FINISHED"}
    runs = clean_scene.volray_results.runs
    assert {r.variant for r in runs} == {"BVR", "FAST"}
    img = bpy.data.images[runs[0].image]
    assert tuple(img.size) == (32, 24) and img.is_float
    pixels = np.empty(32 * 24 * 4, np.float32)
    img.pixels.foreach_get(pixels)
    assert np.isfinite(pixels).all() and pixels[3::4].max() > 0.05

    count = len(bpy.data.images)
    assert bpy.ops.volray.render() == {"FINISHED"}
    assert len(bpy.data.images) == count, "re-rendering must reuse the image datablocks"

    out = tmp_path / "table.md"
    assert bpy.ops.volray.export_table(filepath=str(out), format="MARKDOWN") == {"FINISHED"}
    assert "| BVR |" in out.read_text() and "Volray results" in bpy.data.texts
    assert bpy.ops.volray.show_image(index=0) == {"FINISHED"}


def test_benchmark_and_preview(clean_scene, npy_volume):
    import bpy

    import_volume(bpy, npy_volume)
    props = clean_scene.volray
    props.width = props.height = 24
    props.use_tvs = props.use_rbdv = True
    props.repeats = 1
    assert bpy.ops.volray.benchmark() == {"FINISHED"}
    table = clean_scene.volray_results
    rows = {r.variant: r for r in table.runs}
    assert set(rows) == {"BVR", "TVS", "RBDV", "FAST"}
    assert all(r.parallel_s > 0 and r.sequential_s > 0 and r.speedup > 0 for r in rows.values())
    assert rows["TVS"].samples_shaded < rows["TVS"].samples_taken
    results = json.loads(table.json)
    assert results["devices"]["sequential"]["available"] and results["complete"]
    assert bpy.ops.volray.preview(size=32) == {"FINISHED"}


def test_bad_file_reports_and_changes_nothing(clean_scene, tmp_path):
    import bpy

    bad = tmp_path / "broken.npy"
    bad.write_bytes(b"\x93NUMPY not really")
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match=r"(?i)\.npy"):
        bpy.ops.volray.import_volume(filepath=str(bad))
    assert scene_state(bpy) == before


def test_missing_grid_reports_and_changes_nothing(clean_scene, npy_volume, tmp_path):
    import bpy

    obj = import_volume(bpy, npy_volume)
    vdb = obj["volray_vdb"]
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match="(?i)grid"):
        bpy.ops.volray.import_volume(filepath=vdb, grid="no_such_grid")
    assert scene_state(bpy) == before


def test_missing_device_reports_and_changes_nothing(clean_scene, npy_volume):
    import bpy

    import_volume(bpy, npy_volume)
    clean_scene.volray.device = "no-such-device-anywhere"
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match="no OpenCL device matches"):
        bpy.ops.volray.render()
    assert scene_state(bpy) == before


def test_results_survive_save_and_reopen(clean_scene, npy_volume, tmp_path):
    import bpy

    import_volume(bpy, npy_volume)
    clean_scene.volray.width = clean_scene.volray.height = 16
    assert bpy.ops.volray.render() == {"FINISHED"}
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    assert len(bpy.context.scene.volray_results.runs) == 0
    bpy.ops.wm.open_mainfile(filepath=str(path))
    table = bpy.context.scene.volray_results
    assert [r.variant for r in table.runs] == ["BVR", "FAST"]
    assert all(r.image in bpy.data.images for r in table.runs)
    assert json.loads(table.json)["runs"][0]["variant"] == "BVR"


def test_device_info_reports_the_pocl_device(blender):
    import bpy

    assert bpy.ops.volray.device_info() == {"FINISHED"}


# ---------------------------------------------------------------------- the modal benchmark
class _Event:
    def __init__(self, kind: str):
        self.type = kind
        self.value = "PRESS"


class _WindowManager:
    """Progress and timers as a UI would have them; there are no windows, as in background."""

    windows = ()

    def __init__(self):
        self.progress = []

    def progress_begin(self, lo, hi):
        self.progress.append(("begin", lo, hi))

    def progress_update(self, value):
        self.progress.append(("update", value))

    def progress_end(self):
        self.progress.append(("end",))

    def event_timer_remove(self, timer):
        raise AssertionError("no timer was added")


class _Context:
    """The real context with a stand-in window manager."""

    def __init__(self):
        self.window_manager = _WindowManager()

    def __getattr__(self, name):
        import bpy

        return getattr(bpy.context, name)


def _modal_operator(blender):
    """An object running VOLRAY_OT_benchmark's own modal code (Blender cannot instantiate operators)."""
    import importlib

    cls = importlib.import_module(f"{blender}.addon.blender.ops.benchmark").VOLRAY_OT_benchmark

    class ModalBenchmark:
        bl_idname = cls.bl_idname
        start, modal, _run, _finish = cls.start, cls.modal, cls._run, cls._finish
        _job = _timer = None

        def __init__(self):
            self.reports = []

        def report(self, level, message):
            self.reports.append((next(iter(level)), message))

    return ModalBenchmark()


def test_benchmark_job_steps_and_keeps_a_failed_variant_pending(blender):
    import importlib

    job_cls = importlib.import_module(f"{blender}.addon.blender.ops.benchmark").BenchmarkJob
    ran = []

    def run(variants):
        if variants == ["ESS"]:
            raise RuntimeError("device lost")
        ran.extend(variants)

    job = job_cls(["BVR", "ESS", "FAST"], run)
    job.step()
    with pytest.raises(RuntimeError):
        job.step()
    assert ran == ["BVR"] and job.pending == ["ESS", "FAST"] and job.done == 1 and not job.finished
    assert job.cancel_note() == "benchmark cancelled after 1 of 3 variants (not run: ESS, FAST)"


def test_modal_benchmark_cancel_keeps_rows_marked_incomplete(blender, clean_scene, npy_volume, tmp_path):
    import bpy

    import_volume(bpy, npy_volume)
    props = clean_scene.volray
    props.width = props.height = 16
    props.use_tvs = props.use_rbdv = True
    props.repeats, props.sequential = 1, False
    context, op = _Context(), _modal_operator(blender)
    op.start(context)
    table = clean_scene.volray_results
    assert not table.complete and op._job.total == 4
    assert op.modal(context, _Event("MOUSEMOVE")) == {"PASS_THROUGH"}
    assert op.modal(context, _Event("TIMER")) == {"RUNNING_MODAL"}
    assert op.modal(context, _Event("TIMER")) == {"RUNNING_MODAL"}
    assert [r.variant for r in table.runs] == ["BVR", "TVS"] and not table.complete
    assert op.modal(context, _Event("ESC")) == {"CANCELLED"}
    assert [r.variant for r in table.runs] == ["BVR", "TVS"] and not table.complete
    results = json.loads(table.json)
    assert results["complete"] is False
    assert "benchmark cancelled after 2 of 4 variants (not run: RBDV, FAST)" in results["notes"]
    assert op.reports[-1][0] == "WARNING" and "incomplete" in op.reports[-1][1]
    assert context.window_manager.progress[-1] == ("end",)
    # The export says so too: an incomplete table is never passed off as complete.
    out = tmp_path / "table.json"
    assert bpy.ops.volray.export_table(filepath=str(out), format="JSON") == {"FINISHED"}
    assert json.loads(out.read_text())["complete"] is False

    # Run to the end: every row, and the table complete again.
    op = _modal_operator(blender)
    op.start(context)
    states = [op.modal(context, _Event("TIMER")) for _ in range(4)]
    assert states == [{"RUNNING_MODAL"}] * 3 + [{"FINISHED"}]
    assert [r.variant for r in table.runs] == ["BVR", "TVS", "RBDV", "FAST"] and table.complete
    assert json.loads(table.json)["complete"] is True


def test_modal_benchmark_error_stops_and_marks_incomplete(blender, clean_scene, npy_volume):
    import bpy

    import_volume(bpy, npy_volume)
    props = clean_scene.volray
    props.width = props.height = 12
    props.repeats, props.sequential = 1, False
    context, op = _Context(), _modal_operator(blender)
    op.start(context)
    assert op.modal(context, _Event("TIMER")) == {"RUNNING_MODAL"}
    props.device = "no-such-device-anywhere"
    assert op.modal(context, _Event("TIMER")) == {"CANCELLED"}
    assert op.reports[-1][0] == "ERROR" and "no OpenCL device matches" in op.reports[-1][1]
    table = clean_scene.volray_results
    assert [r.variant for r in table.runs] == ["BVR"] and not table.complete
    assert any("stopped by an error" in note for note in json.loads(table.json)["notes"])


def test_benchmark_invoked_headless_runs_in_execute(clean_scene, npy_volume):
    import bpy

    import_volume(bpy, npy_volume)
    props = clean_scene.volray
    props.width = props.height = 12
    props.repeats, props.sequential = 1, False
    assert bpy.ops.volray.benchmark("INVOKE_DEFAULT") == {"FINISHED"}
    assert clean_scene.volray_results.complete and len(clean_scene.volray_results.runs) == 2


def test_kernel_build_failure_reports_the_build_log(clean_scene, npy_volume, monkeypatch):
    import importlib

    import bpy

    import_volume(bpy, npy_volume)
    errors = importlib.import_module("bl_ext.dev.volray.addon.core.errors")
    pool = importlib.import_module("bl_ext.dev.volray.addon.core.render.pool")

    def broken(spec=None):
        raise errors.KernelBuildError("building fast.cl with -DLANES=8 failed:\nfast.cl:3:5: error: use of undeclared "
                                      "identifier 'shade_packt'")

    monkeypatch.setattr(pool, "parallel_renderer", broken)
    with pytest.raises(RuntimeError, match=r"(?s)building fast.cl.*undeclared identifier 'shade_packt'"):
        bpy.ops.volray.render()


def test_out_of_range_properties_from_scripts(clean_scene):
    props = clean_scene.volray
    props.width = -4  # Blender clamps to the property's limits, as the panel does
    props.step = 0.0
    assert props.width == 1 and props.step == pytest.approx(1 / 64)
    with pytest.raises(TypeError):
        props.transfer = "no-such-preset"
