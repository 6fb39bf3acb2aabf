"""volray.export_table: the results table as Markdown, CSV or JSON, to a file and a Text datablock."""

from __future__ import annotations

import json
from pathlib import Path

import bpy
from bpy.props import EnumProperty
from bpy_extras.io_utils import ExportHelper

from .common import report_error

FORMATS = [("MARKDOWN", "Markdown", "Tables in the thesis's layout", ".md"),
           ("CSV", "CSV", "One row per run", ".csv"),
           ("JSON", "JSON", "The full results object, as the render script writes it", ".json")]


def render_table(results: dict, fmt: str) -> str:
    """The results in one of the export formats."""
    from ...core.measure import results_csv, results_markdown

    if fmt == "MARKDOWN":
        return results_markdown(results)
    if fmt == "CSV":
        return results_csv(results)
    return json.dumps(results, indent=2)


class VOLRAY_OT_export_table(bpy.types.Operator, ExportHelper):
    """Export the speedup table to a file and to a Text datablock"""

    bl_idname = "volray.export_table"
    bl_label = "Export Table"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".md"
    format: EnumProperty(name="Format", items=[f[:3] for f in FORMATS], default="MARKDOWN")

    @classmethod
    def poll(cls, context):
        return bool(context.scene.volray_results.json)

    def check(self, context):
        self.filename_ext = next(f[3] for f in FORMATS if f[0] == self.format)
        return super().check(context)

    def execute(self, context):
        from ...core.errors import VolrayError

        try:
            results = json.loads(context.scene.volray_results.json)
            text = render_table(results, self.format)
            path = Path(bpy.path.abspath(self.filepath))
            if path.is_dir():
                raise VolrayError(f"{path} is a folder: give a file name")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        except OSError as exc:
            return report_error(self, VolrayError(f"cannot write {self.filepath}: {exc.strerror}"))
        except Exception as exc:  # noqa: BLE001
            return report_error(self, exc)
        block = bpy.data.texts.get("Volray results") or bpy.data.texts.new("Volray results")
        block.from_string(text)
        self.report({"INFO"}, f"Wrote {path} and the text 'Volray results'")
        return {"FINISHED"}
