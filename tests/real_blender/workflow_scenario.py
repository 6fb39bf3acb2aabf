"""Background scenario for a real Blender: what a user does with the panel, every reader's format.

Run as ``blender -b --python workflow_scenario.py -- OUT [VOLUME...]``.  It writes one small volume
in each format Volray reads (NumPy .npy and .npz, headerless raw, NRRD, NIfTI, a TIFF stack and a
TIFF folder, a DICOM series, OpenVDB), imports each with ``volray.import_volume`` and compares the
voxels Blender's object holds with what was written; the extra VOLUMEs (real files from
../shared/data) are imported too.  On the last volume it runs EVIC, a render of four variants,
a benchmark with the sequential baseline and the float64 reference, and the table's export, then
saves the .blend.  Everything it saw goes to ``OUT/workflow.json`` for the test to check;
``reopen_scenario.py`` then opens the saved file in a new process.
"""

import importlib
import json
import sys
import traceback
from pathlib import Path

import bpy
import numpy as np

ARGS = sys.argv[sys.argv.index("--") + 1:]
OUT = Path(ARGS[0])
EXTRA = ARGS[1:]
FILES = OUT / "files"
FILES.mkdir(parents=True, exist_ok=True)
REPORT = {"formats": {}, "extra": {}, "errors": []}


def module(name: str):
    """A module of the installed extension (``bl_ext.user_default.volray.addon.<name>``)."""
    package = next(n for n in sys.modules if n.endswith(".addon.blender.engine")).rsplit(".addon.", 1)[0]
    return importlib.import_module(f"{package}.addon.{name}")


def phantom() -> np.ndarray:
    """A shell with a slab through it (uint16, z y x = 20 24 28): structure on every axis."""
    z, y, x = np.mgrid[:20, :24, :28]
    r = np.sqrt(((x - 14) / 1.2) ** 2 + (y - 12) ** 2 + ((z - 10) * 1.1) ** 2)
    shell = np.clip(1.0 - np.abs(r - 8.0) / 2.0, 0.0, 1.0) * 3000.0
    shell[:, 11:13, :] += 800.0
    return np.rint(shell).astype(np.uint16)


def write_formats(data: np.ndarray) -> dict[str, tuple[Path, dict]]:
    """Each format's file and the import options it needs."""
    import nibabel
    import nrrd
    import tifffile

    files = {}
    np.save(FILES / "shell.npy", data)
    files["npy"] = (FILES / "shell.npy", {})
    np.savez(FILES / "shell.npz", shell=data)
    files["npz"] = (FILES / "shell.npz", {})
    data.astype(">u2").tofile(FILES / "shell.raw")
    files["raw"] = (FILES / "shell.raw", {"raw_shape": data.shape, "raw_dtype": "uint16", "raw_endian": "big"})
    nrrd.write(str(FILES / "shell.nrrd"), data.transpose(2, 1, 0))  # NRRD's first axis varies fastest: x
    files["nrrd"] = (FILES / "shell.nrrd", {})
    nibabel.save(nibabel.Nifti1Image(data.transpose(2, 1, 0), np.eye(4)), str(FILES / "shell.nii.gz"))
    files["nifti"] = (FILES / "shell.nii.gz", {})
    tifffile.imwrite(FILES / "shell.tif", data)
    files["tiff"] = (FILES / "shell.tif", {})
    folder = FILES / "tiff_slices"
    folder.mkdir(exist_ok=True)
    for k, plane in enumerate(data):
        tifffile.imwrite(folder / f"slice{k}.tif", plane)
    files["tiff_folder"] = (folder, {})
    files["dicom"] = (write_dicom(data, FILES / "dicom"), {})
    files["mrc"] = (write_mrc(data, FILES / "shell.mrc"), {})
    files["dicomdir"] = (write_dicomdir(FILES / "dicom", FILES / "disc"), {})
    vdb_io = module("core.volumes.vdb_io")
    volume_module = module("core.volumes.volume")
    vdb_io.write_vdb(volume_module.Volume(data.astype(np.float32), name="shell"), FILES / "shell.vdb")
    files["vdb"] = (FILES / "shell.vdb", {})
    return files


def write_mrc(data: np.ndarray, path: Path) -> Path:
    """A density map with its sections along x (MAPC, MAPR, MAPS = 2, 3, 1: columns y, rows z), as
    crystallographic programs write them: the reader must transpose it back."""
    import mrcfile  # one of the extension's own wheels

    with mrcfile.new(str(path), overwrite=True) as mrc:
        mrc.set_data(np.ascontiguousarray(data.transpose(2, 0, 1)))  # (sections x, rows z, columns y), uint16
        mrc.header.mapc, mrc.header.mapr, mrc.header.maps = 2, 3, 1
    return path


def write_dicomdir(series: Path, disc: Path) -> Path:
    """The series as a DICOM file-set (a disc's layout: pydicom's folders and the DICOMDIR that names them)."""
    import pydicom
    from pydicom.fileset import FileSet

    fileset = FileSet()
    for path in sorted(series.iterdir()):
        fileset.add(pydicom.dcmread(path))
    fileset.write(disc)
    return disc / "DICOMDIR"


def write_channels(data: np.ndarray, path: Path) -> tuple[Path, np.ndarray]:
    """A 2-channel OME-TIFF of 2 time points, (t, c, z, y, x): channel c at time t is data + 100 c + 10 t."""
    import tifffile

    stack = np.stack([np.stack([data + 100 * c + 10 * t for c in range(2)]) for t in range(2)]).astype(np.uint16)
    tifffile.imwrite(path, stack, ome=True, metadata={"axes": "TCZYX", "Channel": {"Name": ["DAPI", "GFP"]},
                                                     "PhysicalSizeX": 0.5, "PhysicalSizeY": 0.5,
                                                     "PhysicalSizeZ": 1.0})
    return path, stack


def import_channels(data: np.ndarray) -> dict:
    """The OME-TIFF through the import: an object per channel, each a sequence; each frame's voxels."""
    path, stack = write_channels(data, FILES / "cells.ome.tif")
    before = set(bpy.data.objects)
    assert bpy.ops.volray.import_volume(filepath=str(path)) == {"FINISHED"}
    made = sorted(set(bpy.data.objects) - before, key=lambda o: o.name)
    objects = module("blender.volume_objects")
    seen = {}
    for c, obj in enumerate(made):
        worst = 0.0
        for frame in (1, 2):
            bpy.context.scene.frame_set(frame)
            values = dense(objects.voxels_of(obj, bpy.context.evaluated_depsgraph_get()))
            worst = max(worst, float(np.abs(values - stack[frame - 1, c]).max()))
        seen[obj.name] = {"sequence": bool(obj.data.is_sequence), "frames": int(obj.data.frame_duration),
                          "max_abs_difference": worst}
    bpy.context.scene.frame_set(1)
    return seen


def write_dicom(data: np.ndarray, folder: Path) -> Path:
    """A CT series, one slice per file (rescale 1, intercept 0: the stored values are the voxels)."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir(exist_ok=True)
    series = generate_uid()
    for k, plane in enumerate(data):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
        ds.Modality, ds.SeriesInstanceUID, ds.SeriesNumber, ds.StudyInstanceUID = "CT", series, 1, "1.2.3"
        ds.PatientID, ds.PatientName, ds.StudyID, ds.StudyDate, ds.StudyTime = "P1", "Test", "1", "20260101", "1200"
        ds.InstanceNumber = k + 1
        ds.ImagePositionPatient = [0.0, 0.0, float(k)]
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.PixelSpacing = [1.0, 1.0]
        ds.Rows, ds.Columns = plane.shape
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated = ds.BitsStored = 16
        ds.HighBit, ds.PixelRepresentation = 15, 0
        ds.RescaleSlope, ds.RescaleIntercept = 1.0, 0.0
        ds.PixelData = np.ascontiguousarray(plane).tobytes()
        ds.save_as(folder / f"ct{k:03d}.dcm", enforce_file_format=True)
    return folder


def dense(volume) -> np.ndarray:
    return (volume.to_dense() if volume.layout == "sparse" else volume).data


def import_file(path: Path, options: dict):
    """Import through the operator; the object and its voxels (or the error, recorded)."""
    before = len(bpy.data.objects)
    result = bpy.ops.volray.import_volume(filepath=str(path), **options)
    obj = bpy.context.active_object
    assert result == {"FINISHED"} and len(bpy.data.objects) == before + 1 and obj.type == "VOLUME", result
    return obj, module("blender.volume_objects").voxels_of(obj)


def main() -> None:
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    data = phantom()
    for fmt, (path, options) in write_formats(data).items():
        try:
            obj, voxels = import_file(path, options)
            values = dense(voxels)
            REPORT["formats"][fmt] = {"object": obj.name, "shape": list(values.shape),
                                      "max_abs_difference": float(np.abs(values - data).max()),
                                      "vdb": obj.data.filepath}
        except Exception as exc:  # noqa: BLE001 - recorded; the test names the format that failed
            REPORT["formats"][fmt] = {"error": f"{exc!r}"}
            REPORT["errors"].append(f"{fmt}: {traceback.format_exc()}")
    try:
        REPORT["channels"] = import_channels(data)
    except Exception:  # noqa: BLE001 - recorded; the test says the channel import failed
        REPORT["errors"].append(f"channels: {traceback.format_exc()}")
    obj = None
    for path in EXTRA:
        obj, voxels = import_file(Path(path), {})
        REPORT["extra"][path] = {"object": obj.name, "shape": list(voxels.shape_xyz[::-1]), "layout": voxels.layout}
    if obj is None:
        obj = bpy.data.objects[REPORT["formats"]["npy"]["object"]]
    for other in bpy.data.objects:  # the panel's actions work on the active volume
        other.select_set(other is obj)
    bpy.context.view_layer.objects.active = obj

    props = scene.volray
    props.width, props.height, props.repeats = 96, 72, 1
    for variant in ("bvr", "ert", "ess", "tvs", "rbdv", "fast"):
        setattr(props, f"use_{variant}", variant in ("bvr", "tvs", "rbdv", "fast"))
    assert bpy.ops.volray.evic() == {"FINISHED"}
    evic_module = module("core.measure.evic")
    voxels = module("blender.volume_objects").voxels_of(obj)
    numpy_evic = evic_module.evic(voxels.to_dense() if voxels.layout == "sparse" else voxels).value
    REPORT["evic"] = {"operator": props.evic, "numpy": float(numpy_evic)}
    assert bpy.ops.volray.render() == {"FINISHED"}
    table = scene.volray_results
    REPORT["render"] = {run.variant: {"image": run.image, "alpha_mean": alpha_mean(run.image)} for run in table.runs}
    np.save(OUT / "fast.npy", pixels_of(next(r.image for r in table.runs if r.variant == "FAST")))
    props.sequential, props.reference = True, True
    assert bpy.ops.volray.benchmark() == {"FINISHED"}
    REPORT["benchmark"] = [{"volume": r.volume, "variant": r.variant, "sequential_s": r.sequential_s,
                            "parallel_s": r.parallel_s, "speedup": r.speedup, "psnr_db": r.psnr_db,
                            "max_abs_error": r.max_abs_error} for r in table.runs]
    REPORT["table_volumes"] = [{"name": v.name, "evic": v.evic, "shape": v.shape} for v in table.volumes]
    for fmt, suffix in (("MARKDOWN", "md"), ("CSV", "csv"), ("JSON", "json")):
        target = OUT / f"table.{suffix}"
        assert bpy.ops.volray.export_table(filepath=str(target), format=fmt) == {"FINISHED"}
    REPORT["export"] = sorted(p.name for p in OUT.glob("table.*"))
    bpy.ops.wm.save_as_mainfile(filepath=str(OUT / "workflow.blend"))
    REPORT["saved"] = {"objects": sorted(o.name for o in bpy.data.objects), "runs": len(table.runs),
                       "active": obj.name}


def pixels_of(image_name: str) -> np.ndarray:
    img = bpy.data.images[image_name]
    pixels = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(pixels)
    return pixels.reshape(img.size[1], img.size[0], 4)


def alpha_mean(image_name: str) -> float:
    return float(pixels_of(image_name)[..., 3].mean())


try:
    main()
except Exception:  # noqa: BLE001 - the test reads the traceback from the report
    REPORT["errors"].append(traceback.format_exc())
(OUT / "workflow.json").write_text(json.dumps(REPORT, indent=2, default=str), encoding="utf-8")
print("workflow scenario:", "failed" if REPORT["errors"] else "done", OUT / "workflow.json")
