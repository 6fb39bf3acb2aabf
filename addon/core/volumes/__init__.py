"""Volumes: from a file, or a generator, to voxels in memory.

``volume``       :class:`Volume`, a box of voxels with its spacing, origin and value range
``readers/``     one reader per format (NIfTI, NRRD, DICOM, TIFF, MRC, NumPy, raw) behind :func:`read_volume`
``vdb_io``       OpenVDB files: the ``.vdb`` an import writes, and grids read back dense or sparse
``sparse``       :class:`SparseVolume`, the atlas of non-constant 8^3 bricks and its two-level index
``bricks``       per-brick value ranges, and which bricks a step table leaves visible
``voxel_cache``  the session's voxels of ``.vdb`` files, by path and grid, within a memory budget
``phantoms``     generated volumes with known structure (shells, slabs, Marschner-Lobb, samples)
``importing``    an import's plans: read, check, and write the ``.vdb`` files Blender opens (one per channel,
                 a sequence of them over time)
``grids``        several grids of one volume (density, colour, flame, temperature) on the device's terms
"""

from .grids import GridStack, map_voxels, vector_channels
from .importing import ImportPlan, prepare_import, prepare_imports
from .readers import detect_format, list_grids, read_volume
from .readers.dicom import series_line
from .sparse import SparseVolume
from .vdb_io import list_vdb_grids
from .volume import Volume
from .voxel_cache import VoxelCache

__all__ = ["GridStack", "ImportPlan", "SparseVolume", "Volume", "VoxelCache", "detect_format", "list_grids",
           "list_vdb_grids", "map_voxels", "prepare_import", "prepare_imports", "read_volume", "series_line",
           "vector_channels"]
