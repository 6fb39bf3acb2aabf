"""A structural check of a ``.vdb`` file's header, run before OpenVDB sees the file.

OpenVDB trusts the length and count fields of its file format: a damaged
string length makes it allocate and fill gigabytes (one bit flip in a grid
type name took 30 s and 9 GiB in a test), a damaged tile count makes it loop
for minutes, and invalid UTF-8 in a name aborts the whole process (Blender
too) when the bindings turn it into a Python string.  This module walks the
parts of the layout that carry lengths, counts and text (file header, file
metadata, grid descriptors, each grid's metadata, transform and root node
header) and refuses a file where they are impossible.  It reads only those
small parts, never the node data.

Layout (OpenVDB ``io/Archive.cc``, file formats 220 to 224): magic (int64),
format version, library major and minor (uint32), has-grid-offsets (char),
a compression flag (char, before 222 only), UUID (36 chars), file metadata,
grid count (int32), then per grid a descriptor (unique name, type, instance
parent: strings; grid, block and end offsets: int64) whose grid block starts
with compression flags (uint32, from 222), the grid's metadata, the transform
(type name, map) and the tree (buffer count, background, root tile and child
counts).  Strings are a uint32 length and bytes; metadata is an int32 count of
(name, type name, int32 size, value).
"""

from __future__ import annotations

import os
import struct

from ...errors import ReaderError

_MAGIC = 0x56444220
#: 220 (OpenVDB 2.0, 2013) is the oldest format read: OpenVDB 13 refuses anything before 221, and
#: OpenVDB 12 spent two minutes on a damaged file whose version byte read 156.  From 222
#: (OpenVDB 3.0) the compression flags moved from the file header into each grid.
_OLDEST = 220
_PER_GRID_COMPRESSION = 222
#: Library versions in real files are small (1.1 to 12.0 in the test files).
_NEWEST_LIBRARY = 99
#: Far above any real format version (224 in OpenVDB 12): a larger one is damage.
_NEWEST = 299
#: Longest name OpenVDB writes (grid, metadata, type names); anything longer is damage.
_MAX_NAME = 1 << 16
_MAX_ENTRIES = 1 << 16
#: Serialised sizes of the linear maps (Maps.h ``read``): 5 Vec3d for scale maps, plus a
#: translation; a Mat4d for affine ones.  Frustum maps nest another map and are not checked.
_MAP_BYTES = {
    "UniformScaleMap": 120,
    "ScaleMap": 120,
    "UniformScaleTranslateMap": 144,
    "ScaleTranslateMap": 144,
    "TranslationMap": 24,
    "AffineMap": 128,
    "UnitaryMap": 128,
}
#: Bytes of one value by the type token of a tree name (``Tree_<type>_5_4_3``).
_VALUE_BYTES = {
    "float": 4,
    "double": 8,
    "int32": 4,
    "int64": 8,
    "bool": 1,
    "mask": 1,
    "vec3s": 12,
    "vec3d": 24,
    "vec3i": 12,
    "ptdataidx32": 4,
    "ptdataidx64": 8,
}
#: Value sizes of OpenVDB's fixed-size metadata types (Metadata.cc registrations).
_FIXED = {
    "bool": 1,
    "int32": 4,
    "int64": 8,
    "float": 4,
    "double": 8,
    "vec2i": 8,
    "vec2s": 8,
    "vec2d": 16,
    "vec3i": 12,
    "vec3s": 12,
    "vec3d": 24,
    "vec4i": 16,
    "vec4s": 16,
    "vec4d": 32,
    "mat4s": 64,
    "mat4d": 128,
}
#: The metadata values :meth:`_Reader.metadata` decodes (struct formats, little-endian).
_PLAIN = {"bool": "?", "int32": "i", "int64": "q", "float": "f", "double": "d", "vec3i": "3i", "vec3s": "3f",
          "vec3d": "3d"}


class _Reader:
    """Little-endian reads from an open file that refuse to run past its end."""

    def __init__(self, fh, size: int, path: str) -> None:
        self.fh, self.size, self.path = fh, size, path

    def bytes(self, count: int, what: str) -> bytes:
        if count < 0 or self.fh.tell() + count > self.size:
            raise ReaderError(f"{self.path} is damaged: {what} runs past the end of the file; re-export it")
        return self.fh.read(count)

    def number(self, fmt: str, what: str) -> int:
        return struct.unpack("<" + fmt, self.bytes(struct.calcsize(fmt), what))[0]

    def string(self, what: str, limit: int = _MAX_NAME) -> str:
        length = self.number("I", what)
        if length > limit:
            raise ReaderError(f"{self.path} is damaged: {what} claims {length} bytes; re-export it")
        return self.text(self.bytes(length, what), what)

    def text(self, raw: bytes, what: str) -> str:
        # The bindings turn names and string values into Python str; invalid UTF-8 there
        # aborts the whole process (nanobind's str_from_cstr throws through C++), Blender too.
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ReaderError(f"{self.path} is damaged: {what} is not valid text; re-export it") from None

    def metadata(self, what: str) -> dict:
        """Check one metadata block; its plain values by name (strings, numbers, integer triples)."""
        count = self.number("i", f"{what} count")
        if not 0 <= count <= _MAX_ENTRIES:
            raise ReaderError(f"{self.path} is damaged: {what} claims {count} entries; re-export it")
        values = {}
        for _ in range(count):
            name = self.string(f"{what} name")
            kind = self.string(f"{what} type")
            size = self.number("i", f"{what} value size")
            value = self.bytes(size, f"{what} value")
            # OpenVDB reads a fixed-size value whatever the size field says: a mismatch
            # would leave it reading the rest of the header out of step with this check.
            if kind in _FIXED and size != _FIXED[kind]:
                self.damaged(f"{what} '{kind}' value of {size} bytes")
            if kind == "string":
                values[name] = self.text(value, f"{what} string value")
            elif kind == "__delayedload":
                self.delayed_load(value, what)
            elif kind in _PLAIN and len(value) == struct.calcsize("<" + _PLAIN[kind]):
                unpacked = struct.unpack("<" + _PLAIN[kind], value)
                values[name] = unpacked[0] if len(unpacked) == 1 else list(unpacked)
        return values

    def delayed_load(self, value: bytes, what: str) -> None:
        """Check OpenVDB's per-leaf delayed-load table: its leaf count sizes two allocations."""
        if not value:
            return
        if len(value) < 12:
            self.damaged(f"{what} delayed-load table")
        count, mask_bytes = struct.unpack_from("<II", value)
        # A leaf takes far more than 8 bytes of file, so more leaves than that is damage.
        if count > self.size // 8:
            self.damaged(f"{what} delayed-load table of {count} leaves")
        at = 8 + self._chunk(value, 8, mask_bytes, count, what)
        if at + 4 > len(value):
            self.damaged(f"{what} delayed-load table")
        (size_bytes,) = struct.unpack_from("<I", value, at)
        if size_bytes != 0xFFFFFFFF:
            self._chunk(value, at + 4, size_bytes, count * 8, what)

    def _chunk(self, value: bytes, at: int, stored: int, plain: int, what: str) -> int:
        """Bytes taken by one table: raw (``stored == 0``) or a Blosc chunk of ``plain`` bytes."""
        if stored == 0:
            stored = plain
        elif stored < 16 or at + 16 > len(value) or struct.unpack_from("<I", value, at + 4)[0] > 8 * plain + 4096:
            # The Blosc header's uncompressed size sets a reservation, so it must stay near the count.
            # OpenVDB itself writes more than the count (128 bytes for a mask of 50 leaves), so only
            # sizes far beyond it are damage.
            self.damaged(f"{what} delayed-load table")
        if at + stored > len(value):
            self.damaged(f"{what} delayed-load table")
        return stored

    def damaged(self, what: str) -> None:
        raise ReaderError(f"{self.path} is damaged: {what} is impossible; re-export it")


def check_layout(path: str) -> list[dict]:
    """Refuse a ``.vdb`` file whose header lengths or grid offsets are impossible.

    Returns
    -------
    list of dict
        What the walk saw of each grid, in file order: ``name``, ``tree`` (``Tree_float_5_4_3``...),
        ``type`` (its value type, ``float``, ``double``, ``ptdataidx32``...) and ``metadata`` (its plain
        values: ``class``, ``file_voxel_count``, ``file_bbox_min``...); empty for a stream without grid
        offsets. What an OpenVDB module without some grid type cannot list (Debian's ``pyopenvdb``
        has no double or point grids).

    Raises
    ------
    ReaderError
        Not a VDB file (bad magic), or damaged: a string, metadata value or
        grid offset that points past the end of the file.
    """
    path = os.fspath(path)
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        r = _Reader(fh, size, path)
        if size < 8 or r.number("q", "magic number") != _MAGIC:
            raise ReaderError(f"{path} is not an OpenVDB file (no VDB magic number); check the file")
        version = r.number("I", "format version")
        if version > _NEWEST:
            raise ReaderError(
                f"{path} claims VDB format version {version}, which no OpenVDB writes; the file is damaged"
            )
        if version < _OLDEST:
            raise ReaderError(
                f"{path} has VDB format version {version}, older than OpenVDB 2.0 ({_OLDEST}) or damaged; "
                "re-save it with a current OpenVDB (Houdini, Blender)"
            )
        major, minor = r.number("I", "library version"), r.number("I", "library version")
        if major > _NEWEST_LIBRARY or minor > _NEWEST_LIBRARY:
            # OpenVDB 12 spun for minutes on a file whose minor version byte was flipped.
            raise ReaderError(f"{path} claims OpenVDB library version {major}.{minor}; the file is damaged")
        offsets = r.number("B", "grid offsets flag")
        if version < _PER_GRID_COMPRESSION:
            r.bytes(1, "compression flag")
        r.bytes(36, "file UUID")
        r.metadata("file metadata")
        if not offsets:
            return []  # a stream without offsets: grids follow one another, nothing to seek to
        grids = r.number("i", "grid count")
        if not 0 <= grids <= _MAX_ENTRIES:
            raise ReaderError(f"{path} is damaged: it claims {grids} grids; re-export it")
        return [_check_grid(r, index, version >= _PER_GRID_COMPRESSION) for index in range(grids)]


def _check_grid(r: _Reader, index: int, flags: bool) -> dict:
    """One descriptor and the head of its grid block; leaves the reader at the next descriptor."""
    what = f"grid {index}"
    name = r.string(f"{what} name")
    tree = r.string(f"{what} type")
    parent = r.string(f"{what} instance parent")
    start = r.fh.tell()
    grid_pos, block_pos, end_pos = (r.number("q", f"{what} offsets") for _ in range(3))
    if not start < grid_pos <= block_pos <= end_pos <= r.size:
        r.damaged(f"{what} offsets ({grid_pos}, {block_pos}, {end_pos}) in {r.size} bytes")
    r.fh.seek(grid_pos)
    if flags:
        r.bytes(4, f"{what} compression flags")
    meta = r.metadata(f"{what} metadata")
    transform = r.string(f"{what} transform type")
    if r.fh.tell() > block_pos:
        r.damaged(f"{what} metadata running into its data")
    value = _value_size(tree)
    if not parent and transform in _MAP_BYTES and value:
        _check_root(r, what, _MAP_BYTES[transform], value, block_pos)
    r.fh.seek(end_pos)
    # OpenVDB's unique names end in "\x1e" and a number when several grids share one name
    parts = tree.split("_")
    return {"name": name.split("\x1e")[0], "tree": tree, "metadata": meta,
            "type": parts[1] if len(parts) > 2 and parts[0] == "Tree" else tree}


def _check_root(r: _Reader, what: str, map_bytes: int, value: int, block_pos: int) -> None:
    """The root node's tile and child counts: each would be read in a loop, ~4 billion times if damaged."""
    r.bytes(map_bytes, f"{what} transform")
    r.bytes(4 + value, f"{what} tree header")  # buffer count, background value
    tiles, children = r.number("I", f"{what} tile count"), r.number("I", f"{what} child count")
    # A tile is an origin, a value and a flag; a child at least an origin and two 4096-byte masks.
    if tiles * (13 + value) + children * (12 + 8192) > block_pos - r.fh.tell():
        r.damaged(f"{what} root node of {tiles} tiles and {children} children")


def _value_size(tree: str) -> int | None:
    """Bytes of one value of a tree type such as ``Tree_float_5_4_3`` (``None`` if unknown)."""
    parts = tree.split("_")
    return _VALUE_BYTES.get(parts[1]) if len(parts) > 2 and parts[0] == "Tree" else None
