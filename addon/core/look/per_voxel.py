"""Terms Cycles evaluates per voxel: a nonlinear function of one grid read by a stochastic lookup.

Cycles (5.0 on) reads Principled Volume's attributes with a *stochastic* lookup: one voxel, picked with
the trilinear weights, instead of the trilinear blend (``kernel_image_interp_3d``, "Stochastic Texture
Filtering").  Whatever is linear in the value comes out the same on average; a nonlinear function of it
does not: the expectation of ``f(voxel)`` is the trilinear blend of ``f`` at the eight voxels, not ``f`` of
the blend.  The blackbody (``T^4`` times a colour of ``T``) is such a function: across the edge of a flame,
where the temperature falls from 1500 K to 0 within a voxel, ``f`` of the blend is a third of the blend of
``f`` (measured: a checkerboard of 0 and 2000 K, Cycles 2.6 times Volray without this).  Attribute nodes,
by contrast, Cycles reads with the trilinear blend where what follows is nonlinear (a Math node's power of
a grid renders as Volray renders it), so only the marked terms move.

The material marks such a term ``Op("PER_VOXEL", (x,), width)`` (:data:`.expressions.PER_VOXEL`);
:func:`split_per_voxel` turns each one whose expression reads exactly one grid into a grid of its own,
``x`` evaluated at every voxel of that grid (float64, stored as float32) and read by the kernels and the
reference with their trilinear blend, which is Cycles' expectation.  A term that reads several grids
stays as it is (``x`` at the sample) and is named in the notes.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..volumes import GridStack, map_voxels, vector_channels
from . import expressions as ex


def _marked(node, out: list) -> None:
    if isinstance(node, ex.Op):
        if node.op == ex.PER_VOXEL:
            out.append(node)
            return
        for a in node.args:
            _marked(a, out)
    elif isinstance(node, ex.Ramp):
        _marked(node.fac, out)


def _replace(node, table: dict):
    if isinstance(node, ex.Op):
        if node in table:
            return table[node]
        return ex.Op(node.op, tuple(_replace(a, table) for a in node.args), node.width, node.clamp)
    if isinstance(node, ex.Ramp):
        return ex.Ramp(_replace(node.fac, table), node.stops, node.interpolation, node.output)
    return node


def _unmark(node):
    if isinstance(node, ex.Op):
        args = tuple(_unmark(a) for a in node.args)
        return args[0] if node.op == ex.PER_VOXEL else ex.Op(node.op, args, node.width, node.clamp)
    if isinstance(node, ex.Ramp):
        return ex.Ramp(_unmark(node.fac), node.stops, node.interpolation, node.output)
    return node


def unmarked(material):
    """The material with every per-voxel mark removed: each term evaluated at the sample."""
    return replace(material, scatter=_unmark(material.scatter), absorb=_unmark(material.absorb),
                   emission=_unmark(material.emission))


def split_per_voxel(material, stack: GridStack):
    """``(material, stack)`` with each per-voxel term of one grid made a grid of ``stack`` (see the module
    docstring); the terms that cannot be (several grids, a vector grid, a grid the stack lacks) stay at the
    sample, with a note."""
    found: list = []
    for part in (material.scatter, material.absorb, material.emission):
        _marked(part, found)
    if not found:
        return material, stack
    grids, vectors, notes, table = dict(stack.grids), list(stack.vectors), list(material.notes), {}
    for term in dict.fromkeys(found):
        body = term.args[0]
        names = ex.grids_of(body)
        (name,) = names if len(names) == 1 else (None,)
        if name is None or name in stack.vectors or name not in stack.grids:
            table[term] = _unmark(body)
            notes.append(f"a term of {', '.join(sorted(names)) or 'no grid'} that Cycles averages per voxel is "
                         "evaluated at the sample here")
            continue
        derived, count = f"{name} per voxel", 1
        while derived in grids or f"{derived}.x" in grids:  # a second term of the same grid
            count += 1
            derived = f"{name} per voxel {count}"

        def fn(values, body=body, name=name):
            shape = np.shape(values)
            return np.asarray(ex.evaluate(body, {name: np.asarray(values, np.float64)}, shape), np.float64)

        parts = map_voxels(stack.grids[name], fn, ("per-voxel", body))
        if body.width == 3:
            grids.update(zip(vector_channels(derived), parts, strict=True))
            vectors.append(derived)
        else:
            grids[derived] = parts[0]
        table[term] = ex.Grid(derived, body.width)
    out = replace(material, scatter=ex.fold(_replace(material.scatter, table)),
                  absorb=ex.fold(_replace(material.absorb, table)),
                  emission=ex.fold(_replace(material.emission, table)), notes=tuple(notes))
    return out, GridStack(grids, tuple(vectors), stack.primary, stack.name, dict(stack.info))
