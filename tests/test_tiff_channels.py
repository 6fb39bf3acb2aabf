"""Microscopy TIFF stacks: channels and time points of OME-TIFF and ImageJ hyperstacks, their names and
physical voxel sizes, and the import's plans (one per channel, a VDB file per frame of a time series).

The stacks are written here with tifffile (what microscopes' exporters and Fiji write through); every
voxel holds a distinct value, so a channel, frame or axis mix-up shows.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.errors import ReaderError
from addon.core.volumes import prepare_imports
from addon.core.volumes.readers import list_grids, read_volume

tifffile = pytest.importorskip("tifffile")

T, C, Z, Y, X = 3, 2, 4, 5, 6


def tczyx() -> np.ndarray:
    t, c, z, y, x = np.indices((T, C, Z, Y, X))
    return (10000 * t + 1000 * c + 100 * z + 10 * y + x).astype(np.uint16)


def write_ome(path, data, axes="TCZYX", names=("DAPI", "GFP"), size=(0.5, 0.6, 2.0)):
    metadata = {"axes": axes, "Channel": {"Name": list(names)}}
    if size:
        metadata.update(PhysicalSizeX=size[0], PhysicalSizeY=size[1], PhysicalSizeZ=size[2])
    tifffile.imwrite(path, data, ome=True, metadata=metadata)
    return path


def test_an_ome_tiff_lists_its_channels_and_reads_one_at_a_time_point(tmp_path):
    data = tczyx()
    path = write_ome(tmp_path / "cells.ome.tif", data)
    assert [(e["index"], e["name"], e["frames"], e["shape"]) for e in list_grids(path)] == [
        (0, "DAPI", T, [Z, Y, X]), (1, "GFP", T, [Z, Y, X])]
    with pytest.raises(ReaderError, match=r"holds 2 channels \(DAPI, GFP\); pass channel="):
        read_volume(path)
    for channel, k in (("GFP", 1), (0, 0)):
        for frame in range(T):
            volume = read_volume(path, channel=channel, frame=frame)
            np.testing.assert_array_equal(volume.data, data[frame, k])
    volume = read_volume(path, channel="GFP")
    assert volume.name == "cells.ome GFP"
    assert volume.spacing == pytest.approx((0.5, 0.6, 2.0)) and volume.info["spacing_from"] == "OME PhysicalSize"
    assert volume.info["channels"] == ["DAPI", "GFP"] and volume.info["frames"] == T
    assert read_volume(path, channel=1, spacing=3.0).spacing == (3.0, 3.0, 3.0)
    for bad, message in ((("RFP", 0), r"no channel 'RFP'; its channels are DAPI, GFP"),
                         ((1, T), rf"has {T} time point\(s\); frame {T} does not exist")):
        with pytest.raises(ReaderError, match=message):
            read_volume(path, channel=bad[0], frame=bad[1])


@pytest.mark.parametrize("axes", ["CZYX", "ZCYX", "TZCYX"])
def test_every_axis_order_comes_out_the_same(tmp_path, axes):
    data = tczyx() if "T" in axes else tczyx()[0]
    order = [("TCZYX" if "T" in axes else "CZYX").index(a) for a in axes]
    path = write_ome(tmp_path / "s.ome.tif", np.ascontiguousarray(data.transpose(order)), axes=axes)
    reference = data if "T" in axes else data[None]
    for k in range(C):
        np.testing.assert_array_equal(read_volume(path, channel=k, frame=reference.shape[0] - 1).data,
                                      reference[-1, k])


def test_an_imagej_hyperstack_gives_its_resolution_and_spacing(tmp_path):
    data = tczyx()
    path = tmp_path / "fiji.tif"
    tifffile.imwrite(path, np.ascontiguousarray(data.transpose(0, 2, 1, 3, 4)), imagej=True,
                     metadata={"axes": "TZCYX", "spacing": 2.5, "unit": "um"}, resolution=(1 / 0.4, 1 / 0.8))
    volume = read_volume(path, channel=1, frame=2)
    np.testing.assert_array_equal(volume.data, data[2, 1])
    assert volume.spacing == pytest.approx((0.4, 0.8, 2.5))
    assert volume.info["spacing_from"] == "ImageJ resolution and spacing (um)"
    assert [e["name"] for e in list_grids(path)] == ["channel 0", "channel 1"]


def test_a_plain_stack_keeps_spacing_one_and_its_single_channel(tmp_path):
    data = tczyx()[0, 0]
    tifffile.imwrite(tmp_path / "plain.tif", data, photometric="minisblack")
    volume = read_volume(tmp_path / "plain.tif")
    np.testing.assert_array_equal(volume.data, data)
    assert volume.spacing == (1.0, 1.0, 1.0) and volume.info["spacing_from"] == "none in the file: 1"


def test_the_import_plans_one_object_per_channel_and_a_file_per_frame(tmp_path):
    from addon.core.volumes import vdb_io

    if not vdb_io.has_openvdb():
        pytest.skip("no OpenVDB Python module (needs Blender/bpy 4.4+)")
    data = tczyx()
    path = write_ome(tmp_path / "cells.ome.tif", data)
    cache = tmp_path / "cache"
    told = []
    plans = prepare_imports(path, cache, progress=lambda done, total: told.append((done, total)))
    assert [p.volume.name for p in plans] == ["cells.ome DAPI", "cells.ome GFP"]
    assert told == [(T, C * T), (C * T, C * T)]
    for k, plan in enumerate(plans):
        assert plan.created and len(plan.frames) == T and plan.vdb_path == plan.frames[0]
        assert [f.name[-9:] for f in plan.frames] == ["_0001.vdb", "_0002.vdb", "_0003.vdb"]
        for frame, file in enumerate(plan.frames):
            back = vdb_io.read_vdb(str(file), layout="dense")
            np.testing.assert_array_equal(back.data, data[frame, k].astype(np.float32))
    again = prepare_imports(path, cache)
    assert [p.frames for p in again] == [p.frames for p in plans] and not any(p.created for p in again)
    plans[1].discard()
    assert plans[0].frames[0].exists() and not any(f.exists() for f in plans[1].frames)


def test_the_command_line_takes_a_channel_and_a_frame(tmp_path, capsys):
    import json

    from addon.core.cli import main

    path = write_ome(tmp_path / "cells.ome.tif", tczyx())
    assert main(["evic", str(path)]) == 2
    assert "holds 2 channels (DAPI, GFP)" in capsys.readouterr().err
    out = tmp_path / "e.json"
    assert main(["evic", str(path), "--channel", "GFP", "--frame", "2", "--json", str(out)]) == 0
    assert main(["evic", str(path), "--channel", "1", "--frame", "2"]) == 0
    capsys.readouterr()
    assert json.loads(out.read_text())[0]["volume"] == "cells.ome GFP"
