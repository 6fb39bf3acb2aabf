"""Per-sample expressions of a volume material: what the nodes between a grid and an input compute.

A material's coefficients (scattering, absorption, emission) are small expression trees over the
volume's grids at a sample: :class:`Const`, :class:`Grid` (a grid by name), :class:`Op` (Blender's
Math, Map Range and the colour conversions) and :class:`Ramp` (a ColorRamp).  Every node is 1 wide
(a float) or 3 wide (a colour); a float used where a colour is wanted is broadcast, a colour used
where a float is wanted becomes its luminance, as Blender's sockets convert them.

One tree is evaluated three ways, so the three cannot disagree on what a node means:

* :func:`evaluate`, numpy on arrays of samples (float64 in the reference, float32 for tests);
* :func:`bounds`, interval arithmetic on per-brick value ranges: which bricks can have nonzero
  extinction or emission (empty space skipping under the material model);
* :func:`compile_cl`, OpenCL C for ``kernels/material.h``, one statement per node, shared
  subexpressions once, on the kernels' vector type ``vf`` (a packet of rays or one ray).

:func:`fold` replaces every subtree without a grid by its value, on the host, before any of them.
The math follows Cycles' SVM (``intern/cycles/kernel/svm/math_util.h``: the *safe* division, power,
logarithm, square root and modulo), so a material renders the numbers Cycles computes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Blender's luminance weights for a colour read as a float (Rec. 709 primaries, the scene-linear default).
LUMINANCE = (0.2126, 0.7152, 0.0722)


# ------------------------------------------------------------------ nodes
@dataclass(frozen=True)
class Const:
    """A constant: one value (a float) or three (a colour)."""

    value: tuple[float, ...]

    @property
    def width(self) -> int:
        return len(self.value)


@dataclass(frozen=True)
class Grid:
    """A grid's value at the sample, by name; ``width`` 3 reads a vector (colour) grid's three channels,
    ``width`` 1 a float grid, or a vector grid's average (as Cycles' float lookup of a vector grid)."""

    name: str
    width: int = 1


@dataclass(frozen=True)
class Op:
    """An operation on its arguments (floats broadcast to colours where another argument is a colour)."""

    op: str
    args: tuple
    width: int = 1
    clamp: bool = False  # the Math node's *Clamp*: the result to 0..1


@dataclass(frozen=True)
class Ramp:
    """A ColorRamp of its factor: ``output`` "color" (3 wide) or "alpha" (1 wide).

    ``stops`` are ``(position, (r, g, b, a))`` sorted by position; ``interpolation`` is Blender's
    (LINEAR, CONSTANT, EASE; the others are approximated by LINEAR, which the translation reports).
    """

    fac: object
    stops: tuple
    interpolation: str = "LINEAR"
    output: str = "color"

    @property
    def width(self) -> int:
        return 3 if self.output == "color" else 1


def const(*values: float) -> Const:
    return Const(tuple(float(v) for v in values))


ZERO, ONE = const(0.0), const(1.0)
BLACK = const(0.0, 0.0, 0.0)

#: Elementwise operations and their arity (Blender's Math node names, plus the few the shaders need).
UNARY = {"SQRT", "INVERSE_SQRT", "ABSOLUTE", "EXPONENT", "SIGN", "ROUND", "FLOOR", "CEIL", "TRUNC", "FRACT",
         "SINE", "COSINE", "TANGENT", "ARCSINE", "ARCCOSINE", "ARCTANGENT", "SINH", "COSH", "TANH", "RADIANS",
         "DEGREES", "NEGATE", "ONE_MINUS", "CLAMP01", "MAX0"}
BINARY = {"ADD", "SUBTRACT", "MULTIPLY", "DIVIDE", "POWER", "LOGARITHM", "MINIMUM", "MAXIMUM", "LESS_THAN",
          "GREATER_THAN", "MODULO", "FLOORED_MODULO", "ARCTAN2", "SNAP", "PINGPONG"}
TERNARY = {"MULTIPLY_ADD", "COMPARE", "SMOOTH_MIN", "SMOOTH_MAX", "WRAP", "MIX"}
#: Width-changing operations: a colour's luminance, its average, one channel; three floats as a colour.
SPECIAL = {"LUMINANCE": 1, "AVERAGE": 1, "CHANNEL0": 1, "CHANNEL1": 1, "CHANNEL2": 1, "COMBINE": 3,
           "MAP_RANGE": 1, "BLACKBODY": 3}
#: ``Op("PER_VOXEL", (x,), x.width)``: ``x`` is a function of one grid that Cycles evaluates at one voxel picked
#: with the trilinear weights (its stochastic lookup), so its expectation is ``x`` per voxel, interpolated;
#: :func:`~.per_voxel.split_per_voxel` makes such a term a grid of its own.  Where it stays (it names several
#: grids), it is ``x`` at the sample.
PER_VOXEL = "PER_VOXEL"
#: Map Range's interpolations.
MAP_RANGE_MODES = ("LINEAR", "STEPPED", "SMOOTHSTEP", "SMOOTHERSTEP")


def op(name: str, *args, clamp: bool = False) -> Op:
    """An elementwise operation; its width is the widest argument's."""
    if name not in UNARY | BINARY | TERNARY:
        raise ValueError(f"unknown operation {name}")
    arity = 1 if name in UNARY else 2 if name in BINARY else 3
    if len(args) != arity:
        raise ValueError(f"{name} takes {arity} arguments, got {len(args)}")
    return Op(name, tuple(args), max(a.width for a in args), clamp)


def luminance(node) -> object:
    """A colour as a float (Blender's colour-to-float socket conversion)."""
    return node if node.width == 1 else Op("LUMINANCE", (node,), 1)


def as_color(node) -> object:
    """A float as a colour (grey); a colour unchanged."""
    return node if node.width == 3 else Op("COMBINE", (node, node, node), 3)


def map_range(value, from_min, from_max, to_min, to_max, mode: str = "LINEAR", steps=None,
              clamp: bool = True) -> Op:
    """Blender's Map Range (float): ``to_min + factor * (to_max - to_min)``, factor by ``mode``."""
    if mode not in MAP_RANGE_MODES:
        raise ValueError(f"unknown Map Range interpolation {mode}")
    args = tuple(luminance(a) for a in (value, from_min, from_max, to_min, to_max, steps or const(4.0)))
    return Op("MAP_RANGE", args + (const(MAP_RANGE_MODES.index(mode)),), 1, clamp)


def grids_of(node) -> set[str]:
    """The names of the grids a tree reads."""
    if isinstance(node, Grid):
        return {node.name}
    if isinstance(node, Op):
        return set().union(*(grids_of(a) for a in node.args))
    if isinstance(node, Ramp):
        return grids_of(node.fac)
    return set()


def rename_grids(node, names: dict[str, object]):
    """The tree with each :class:`Grid` replaced by ``names[grid.name]`` (a node), where given."""
    if isinstance(node, Grid):
        found = names.get(node.name)
        if found is None:
            return node
        return found if found.width == node.width else (luminance(found) if node.width == 1 else as_color(found))
    if isinstance(node, Op):
        return Op(node.op, tuple(rename_grids(a, names) for a in node.args), node.width, node.clamp)
    if isinstance(node, Ramp):
        return Ramp(rename_grids(node.fac, names), node.stops, node.interpolation, node.output)
    return node


# ------------------------------------------------------------------ numpy semantics (Cycles' safe math)
def _safe_divide(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b != 0.0, a / np.where(b != 0.0, b, 1.0), 0.0)


def _safe_power(a, b):
    # Cycles' safe_powf: 0 where a < 0 and b is not an integer
    with np.errstate(all="ignore"):
        bad = (a < 0.0) & (b != np.trunc(b))
        return np.where(bad, 0.0, np.power(np.where(bad, 1.0, a), b))


def _safe_log(a, b):
    with np.errstate(all="ignore"):
        ok = (a > 0.0) & (b > 0.0)
        return np.where(ok, np.log(np.where(ok, a, 1.0)) / _safe_nonzero(np.log(np.where(ok, b, 2.0))), 0.0)


def _safe_nonzero(x):
    return np.where(x != 0.0, x, 1.0)


def _safe_sqrt(a):
    return np.sqrt(np.maximum(a, 0.0))


def _safe_inverse_sqrt(a):
    with np.errstate(divide="ignore"):
        return np.where(a > 0.0, 1.0 / np.sqrt(np.where(a > 0.0, a, 1.0)), 0.0)


def _safe_modulo(a, b):
    with np.errstate(all="ignore"):
        return np.where(b != 0.0, np.fmod(a, np.where(b != 0.0, b, 1.0)), 0.0)


def _floored_modulo(a, b):
    with np.errstate(all="ignore"):
        return np.where(b != 0.0, a - np.floor(a / np.where(b != 0.0, b, 1.0)) * b, 0.0)


def _wrap(value, hi, lo):
    span = hi - lo
    with np.errstate(all="ignore"):
        return np.where(span != 0.0, value - span * np.floor((value - lo) / np.where(span != 0.0, span, 1.0)), lo)


def _pingpong(a, b):
    with np.errstate(all="ignore"):
        return np.where(b != 0.0, np.abs(_floored_modulo(a - b, 2.0 * b) - b), 0.0)


def _snap(a, b):
    with np.errstate(all="ignore"):
        return np.where(b != 0.0, np.floor(a / np.where(b != 0.0, b, 1.0)) * b, 0.0)


def _smooth_min(a, b, c):
    h = np.maximum(c - np.abs(a - b), 0.0) / np.where(c != 0.0, c, 1.0)
    return np.where(c != 0.0, np.minimum(a, b) - h * h * h * c * (1.0 / 6.0), np.minimum(a, b))


def _smoothstep(edge0, edge1, x):
    t = np.clip(_safe_divide(x - edge0, edge1 - edge0), 0.0, 1.0)
    return np.where(x < edge0, 0.0, np.where(x >= edge1, 1.0, t * t * (3.0 - 2.0 * t)))


def _smootherstep(edge0, edge1, x):
    t = np.clip(_safe_divide(x - edge0, edge1 - edge0), 0.0, 1.0)
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def _map_range(v, fmin, fmax, tmin, tmax, steps, mode, clamp):
    mode = MAP_RANGE_MODES[int(np.asarray(mode).reshape(-1)[0])]
    if mode == "LINEAR":
        factor = _safe_divide(v - fmin, fmax - fmin)
    elif mode == "STEPPED":
        factor = _safe_divide(v - fmin, fmax - fmin)
        factor = np.where(steps > 0.0, np.floor(factor * (steps + 1.0)) / np.where(steps > 0.0, steps, 1.0), 0.0)
    elif mode == "SMOOTHSTEP":
        factor = np.where(fmin > fmax, 1.0 - _smoothstep(fmax, fmin, v), _smoothstep(fmin, fmax, v))
    else:
        factor = np.where(fmin > fmax, 1.0 - _smootherstep(fmax, fmin, v), _smootherstep(fmin, fmax, v))
    result = tmin + factor * (tmax - tmin)
    if clamp and mode in ("LINEAR", "STEPPED"):
        result = np.where(tmin > tmax, np.clip(result, tmax, tmin), np.clip(result, tmin, tmax))
    return result


NUMPY = {
    "ADD": np.add, "SUBTRACT": np.subtract, "MULTIPLY": np.multiply, "DIVIDE": _safe_divide,
    "POWER": _safe_power, "LOGARITHM": _safe_log, "MINIMUM": np.minimum, "MAXIMUM": np.maximum,
    "LESS_THAN": lambda a, b: (a < b).astype(np.float64), "GREATER_THAN": lambda a, b: (a > b).astype(np.float64),
    "MODULO": _safe_modulo, "FLOORED_MODULO": _floored_modulo, "ARCTAN2": np.arctan2, "SNAP": _snap,
    "PINGPONG": _pingpong,
    "SQRT": _safe_sqrt, "INVERSE_SQRT": _safe_inverse_sqrt, "ABSOLUTE": np.abs, "EXPONENT": np.exp,
    "SIGN": np.sign, "ROUND": lambda a: np.floor(a + 0.5), "FLOOR": np.floor, "CEIL": np.ceil,
    "TRUNC": np.trunc, "FRACT": lambda a: a - np.floor(a), "SINE": np.sin, "COSINE": np.cos,
    "TANGENT": np.tan, "ARCSINE": lambda a: np.arcsin(np.clip(a, -1.0, 1.0)) * (np.abs(a) <= 1.0),
    "ARCCOSINE": lambda a: np.where(np.abs(a) <= 1.0, np.arccos(np.clip(a, -1.0, 1.0)), 0.0),
    "ARCTANGENT": np.arctan, "SINH": np.sinh, "COSH": np.cosh, "TANH": np.tanh, "RADIANS": np.radians,
    "DEGREES": np.degrees, "NEGATE": np.negative, "ONE_MINUS": lambda a: 1.0 - a,
    "CLAMP01": lambda a: np.clip(a, 0.0, 1.0), "MAX0": lambda a: np.maximum(a, 0.0),
    "MULTIPLY_ADD": lambda a, b, c: a * b + c,
    "COMPARE": lambda a, b, c: (np.abs(a - b) <= np.maximum(c, 1e-5)).astype(np.float64),
    "SMOOTH_MIN": _smooth_min, "SMOOTH_MAX": lambda a, b, c: -_smooth_min(-a, -b, c),
    "WRAP": _wrap, "MIX": lambda f, a, b: a + (b - a) * f,
}


def _ramp_numpy(node: Ramp, fac):
    t = np.clip(np.asarray(fac, dtype=np.float64), 0.0, 1.0)
    positions = [p for p, _ in node.stops]
    colours = np.array([c for _, c in node.stops], dtype=np.float64)
    result = np.broadcast_to(colours[0], t.shape + (4,)).copy()
    for i in range(1, len(positions)):
        p0, p1 = positions[i - 1], positions[i]
        if node.interpolation == "CONSTANT":
            w = (t >= p1).astype(np.float64)
        else:
            w = np.clip(_safe_divide(t - p0, np.full_like(t, p1 - p0)), 0.0, 1.0) if p1 > p0 else (t >= p1) * 1.0
            if node.interpolation == "EASE":
                w = w * w * (3.0 - 2.0 * w)
        result = result + (colours[i] - result) * w[..., None]
    return result[..., :3] if node.output == "color" else result[..., 3]


def evaluate(node, grids: dict[str, np.ndarray], shape: tuple[int, ...] = ()) -> np.ndarray:
    """The tree's value at every sample: shape ``shape`` for a float, ``shape + (3,)`` for a colour.

    ``grids`` maps a grid's name to its samples, ``shape`` (a float grid) or ``shape + (3,)`` (a vector
    grid); a grid the tree names that is missing reads 0, as Cycles' attribute lookup of a missing grid.
    """
    shape = tuple(shape)
    memo: dict[int, np.ndarray] = {}

    def value(n):
        key = id(n)
        if key in memo:
            return memo[key]
        if isinstance(n, Const):
            out = np.broadcast_to(np.asarray(n.value[0] if n.width == 1 else n.value, np.float64),
                                  shape if n.width == 1 else shape + (3,))
        elif isinstance(n, Grid):
            g = grids.get(n.name)
            if g is None:
                out = np.zeros(shape if n.width == 1 else shape + (3,))
            else:
                g = np.asarray(g, dtype=np.float64)
                vector = g.ndim == len(shape) + 1
                if n.width == 1:
                    out = g.mean(axis=-1) if vector else g
                else:
                    out = g if vector else np.repeat(g[..., None], 3, axis=-1)
        elif isinstance(n, Ramp):
            out = _ramp_numpy(n, value(n.fac))
        else:
            out = _op_numpy(n, [value(a) for a in n.args], shape)
        memo[key] = out
        return out

    return value(node)


def _widen(a, shape):
    return a if a.shape[-1:] == (3,) and a.ndim == len(shape) + 1 else np.repeat(np.asarray(a)[..., None], 3, -1)


def _op_numpy(n: Op, args, shape):
    if n.op == "LUMINANCE":
        a = args[0]
        return a[..., 0] * LUMINANCE[0] + a[..., 1] * LUMINANCE[1] + a[..., 2] * LUMINANCE[2]
    if n.op == "AVERAGE":
        return args[0].mean(axis=-1)
    if n.op.startswith("CHANNEL"):
        return args[0][..., int(n.op[-1])]
    if n.op == "COMBINE":
        return np.stack([np.broadcast_to(a, shape) for a in args], axis=-1)
    if n.op == "MAP_RANGE":
        return _map_range(*args, clamp=n.clamp)
    if n.op == "BLACKBODY":
        from .blackbody import blackbody_rgb

        return blackbody_rgb(args[0])
    if n.op == PER_VOXEL:
        return args[0]
    if n.width == 3:
        args = [_widen(np.broadcast_to(a, shape) if a.ndim < len(shape) else a, shape) for a in args]
    out = NUMPY[n.op](*args)
    return np.clip(out, 0.0, 1.0) if n.clamp else out


# ------------------------------------------------------------------ folding
def fold(node):
    """The tree with every grid-free subtree replaced by its value, and the trivial identities removed
    (``x * 0``, ``x * 1``, ``x + 0``, ``mix`` at a constant 0 or 1): what the kernel is left to compute."""
    if isinstance(node, (Const, Grid)):
        return node
    if isinstance(node, Ramp):
        fac = fold(node.fac)
        folded = Ramp(fac, node.stops, node.interpolation, node.output)
        if isinstance(fac, Const):
            return _to_const(evaluate(folded, {}, ()), node.width)
        return folded
    args = tuple(fold(a) for a in node.args)
    n = Op(node.op, args, node.width, node.clamp)
    if all(isinstance(a, Const) for a in args):
        return _to_const(evaluate(n, {}, ()), n.width)
    return _simplify(n)


def _to_const(value, width: int) -> Const:
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    return Const(tuple(float(x) for x in v)) if width == 3 else Const((float(v[0]),))


def _is(node, value: float) -> bool:
    return isinstance(node, Const) and all(v == value for v in node.value)


def _simplify(n: Op):
    a = n.args
    if n.clamp:
        return n
    if n.op == "MULTIPLY":
        if _is(a[0], 0.0) or _is(a[1], 0.0):
            return Const((0.0,) * n.width)
        if _is(a[0], 1.0) and a[1].width == n.width:
            return a[1]
        if _is(a[1], 1.0) and a[0].width == n.width:
            return a[0]
    if n.op == "ADD":
        if _is(a[0], 0.0) and a[1].width == n.width:
            return a[1]
        if _is(a[1], 0.0) and a[0].width == n.width:
            return a[0]
    if n.op == "SUBTRACT" and _is(a[1], 0.0) and a[0].width == n.width:
        return a[0]
    if n.op == "MIX" and isinstance(a[0], Const):
        if _is(a[0], 0.0) and a[1].width == n.width:
            return a[1]
        if _is(a[0], 1.0) and a[2].width == n.width:
            return a[2]
    if n.op in ("MAX0", "CLAMP01") and isinstance(a[0], Op) and a[0].op == n.op:
        return a[0]
    return n


def is_zero(node) -> bool:
    """Whether a (folded) tree is the constant 0 in every channel."""
    return _is(node, 0.0)


# ------------------------------------------------------------------ interval bounds
def bounds(node, ranges: dict[str, tuple[np.ndarray, np.ndarray]], count: int):
    """``(lo, hi)`` of the tree over boxes of grid values: ``ranges[name] = (lo, hi)``, each of shape
    ``(count,)`` (a float grid) or ``(count, 3)`` (a vector grid), one per brick.

    Conservative: an operation whose range is not worked out here gives ``(-inf, inf)``, so a brick is
    never wrongly called empty.  A missing grid reads 0, as in :func:`evaluate`.
    """
    memo: dict[int, tuple] = {}

    def rng(n):
        key = id(n)
        if key not in memo:
            memo[key] = _bounds(n, rng, ranges, count)
        return memo[key]

    lo, hi = rng(node)
    shape = (count,) if node.width == 1 else (count, 3)
    return np.broadcast_to(lo, shape), np.broadcast_to(hi, shape)


def _full(width: int, count: int, value: float):
    return np.full((count,) if width == 1 else (count, 3), value)


def _bounds(n, rng, ranges, count):
    if isinstance(n, Const):
        v = np.asarray(n.value[0] if n.width == 1 else n.value, dtype=np.float64)
        v = np.broadcast_to(v, (count,) if n.width == 1 else (count, 3))
        return v, v
    if isinstance(n, Grid):
        if n.name not in ranges:
            return _full(n.width, count, 0.0), _full(n.width, count, 0.0)
        lo, hi = (np.asarray(x, dtype=np.float64) for x in ranges[n.name])
        vector = lo.ndim == 2
        if n.width == 1:
            return (lo.mean(axis=1), hi.mean(axis=1)) if vector else (lo, hi)
        return (lo, hi) if vector else (np.repeat(lo[:, None], 3, 1), np.repeat(hi[:, None], 3, 1))
    if isinstance(n, Ramp):
        flo, fhi = rng(n.fac)
        return _ramp_bounds(n, np.clip(flo, 0.0, 1.0), np.clip(fhi, 0.0, 1.0))
    args = [rng(a) for a in n.args]
    if n.width == 3 and n.op not in SPECIAL:  # elementwise: floats broadcast to colours
        args = [(lo if lo.ndim == 2 else np.repeat(lo[:, None], 3, 1), hi if hi.ndim == 2 else np.repeat(hi[:, None], 3, 1))
                for lo, hi in args]
    lo, hi = _op_bounds(n, args, count)
    if n.clamp and n.op != "MAP_RANGE":  # the Math node's Clamp; Map Range's clamps to its own ends
        lo, hi = np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)
    return lo, hi


def _corners(f, a, b):
    """Range of f over the box a x b from its four corners (right for f monotone in each argument)."""
    vals = [f(x, y) for x in a for y in b]
    return np.minimum.reduce(vals), np.maximum.reduce(vals)


def _op_bounds(n: Op, args, count):
    inf = _full(n.width, count, np.inf)
    unknown = (-inf, inf)
    o = n.op
    if o == "LUMINANCE":
        lo, hi = args[0]
        w = np.asarray(LUMINANCE)
        return lo @ w, hi @ w
    if o == "AVERAGE":
        return args[0][0].mean(axis=1), args[0][1].mean(axis=1)
    if o.startswith("CHANNEL"):
        c = int(o[-1])
        return args[0][0][:, c], args[0][1][:, c]
    if o == "COMBINE":
        return np.stack([a[0] for a in args], 1), np.stack([a[1] for a in args], 1)
    if o == PER_VOXEL:
        return args[0]
    if o in ("ADD",):
        return args[0][0] + args[1][0], args[0][1] + args[1][1]
    if o == "SUBTRACT":
        return args[0][0] - args[1][1], args[0][1] - args[1][0]
    if o == "MULTIPLY":
        with np.errstate(invalid="ignore"):
            lo, hi = _corners(np.multiply, args[0], args[1])
        return np.nan_to_num(lo, nan=-np.inf), np.nan_to_num(hi, nan=np.inf)
    if o == "MULTIPLY_ADD":
        with np.errstate(invalid="ignore"):
            lo, hi = _corners(np.multiply, args[0], args[1])
        return np.nan_to_num(lo, nan=-np.inf) + args[2][0], np.nan_to_num(hi, nan=np.inf) + args[2][1]
    if o == "MIX":  # a + (b - a) f with f in [flo, fhi]: the extremes are at the ends of every interval
        (flo, fhi), (alo, ahi), (blo, bhi) = args
        cands = [x + (y - x) * f for f in (flo, fhi) for x in (alo, ahi) for y in (blo, bhi)]
        return np.minimum.reduce(cands), np.maximum.reduce(cands)
    if o in ("MINIMUM", "MAXIMUM"):
        f = np.minimum if o == "MINIMUM" else np.maximum
        return f(args[0][0], args[1][0]), f(args[0][1], args[1][1])
    if o in ("MAX0", "CLAMP01", "EXPONENT", "SQRT", "FLOOR", "CEIL", "TRUNC", "ROUND", "SIGN", "TANH",
             "ARCTANGENT", "SINH", "RADIANS", "DEGREES"):  # monotone non-decreasing
        f = {"MAX0": lambda x: np.maximum(x, 0.0), "CLAMP01": lambda x: np.clip(x, 0.0, 1.0),
             "SQRT": _safe_sqrt, "ROUND": lambda x: np.floor(x + 0.5)}.get(o) or NUMPY[o]
        with np.errstate(over="ignore"):
            return f(args[0][0]), f(args[0][1])
    if o in ("NEGATE", "ONE_MINUS"):
        f = NUMPY[o]
        return f(args[0][1]), f(args[0][0])
    if o == "ABSOLUTE":
        lo, hi = args[0]
        return np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi))), np.maximum(np.abs(lo), np.abs(hi))
    if o == "DIVIDE":  # only a divisor bounded away from 0 is worked out; the safe division of 0 gives 0
        (alo, ahi), (blo, bhi) = args
        away = (blo > 0) | (bhi < 0)
        with np.errstate(all="ignore"):
            lo, hi = _corners(lambda x, y: x / np.where(away, y, 1.0), (alo, ahi), (blo, bhi))
        lo = np.where(away, lo, np.minimum(np.minimum(lo, 0.0), -np.inf))
        hi = np.where(away, hi, np.inf)
        zero = (alo == 0) & (ahi == 0)
        return np.where(zero, 0.0, lo), np.where(zero, 0.0, hi)
    if o == "POWER":  # a non-negative base: monotone in both for base >= 1, and bounded by the corners otherwise
        (alo, ahi), (blo, bhi) = args
        ok = alo >= 0
        with np.errstate(all="ignore"):
            lo, hi = _corners(lambda x, y: np.power(np.maximum(x, 0.0), y), (alo, ahi), (blo, bhi))
        zero_exp = (blo <= 0) & (bhi >= 0)
        lo, hi = np.where(zero_exp, np.minimum(lo, 1.0), lo), np.where(zero_exp, np.maximum(hi, 1.0), hi)
        lo = np.nan_to_num(lo, nan=-np.inf, posinf=np.inf)
        hi = np.nan_to_num(hi, nan=np.inf, posinf=np.inf)
        return np.where(ok, lo, -np.inf), np.where(ok, hi, np.inf)
    if o in ("LESS_THAN", "GREATER_THAN", "COMPARE"):
        return _full(n.width, count, 0.0), _full(n.width, count, 1.0)
    if o == "MAP_RANGE":
        return _map_range_bounds(args, n.clamp, count)
    if o == "BLACKBODY":  # colours of a blackbody are positive above 800 K; the range is the table's
        from .blackbody import blackbody_bounds

        return blackbody_bounds(args[0][0], args[0][1])
    return unknown


def _map_range_bounds(args, clamp: bool, count: int):
    """Map Range with constant ends is monotone in its value in every mode (the factor is, and floor and
    the smoothsteps keep order), so its range over [lo, hi] is that of its values at the two ends."""
    (vlo, vhi), *ends, (mode, _) = args
    if not all(np.array_equal(lo, hi) for lo, hi in ends):  # the translation folds them to constants
        return np.full(count, -np.inf), np.full(count, np.inf)
    fixed = [lo for lo, _ in ends]
    r0 = _map_range(vlo, *fixed, mode, clamp)
    r1 = _map_range(vhi, *fixed, mode, clamp)
    return np.minimum(r0, r1), np.maximum(r0, r1)


def _ramp_bounds(node: Ramp, lo, hi):
    """Min and max of a ramp over each [lo, hi]: at the ends and at every stop inside."""
    samples = [_ramp_numpy(node, lo), _ramp_numpy(node, hi)]
    for p, colour in node.stops:
        inside = (lo < p) & (p < hi)
        v = np.asarray(colour[:3] if node.output == "color" else colour[3], dtype=np.float64)
        at = np.broadcast_to(v, samples[0].shape)
        # CONSTANT jumps at p: the value just below p is the previous stop's, already among the samples
        samples.append(np.where(inside[..., None] if node.output == "color" else inside, at, samples[0]))
    stack = np.stack(samples)
    return stack.min(axis=0), stack.max(axis=0)


# ------------------------------------------------------------------ OpenCL
_CL_UNARY = {
    "SQRT": "m_safe_sqrt({0})", "INVERSE_SQRT": "m_safe_inverse_sqrt({0})", "ABSOLUTE": "fabs({0})",
    "EXPONENT": "exp({0})", "SIGN": "sign({0})", "ROUND": "floor({0} + 0.5f)", "FLOOR": "floor({0})",
    "CEIL": "ceil({0})", "TRUNC": "trunc({0})", "FRACT": "({0} - floor({0}))", "SINE": "sin({0})",
    "COSINE": "cos({0})", "TANGENT": "tan({0})", "ARCSINE": "m_safe_asin({0})", "ARCCOSINE": "m_safe_acos({0})",
    "ARCTANGENT": "atan({0})", "SINH": "sinh({0})", "COSH": "cosh({0})", "TANH": "tanh({0})",
    "RADIANS": "({0} * 0.017453292519943295f)", "DEGREES": "({0} * 57.29577951308232f)", "NEGATE": "(-{0})",
    "ONE_MINUS": "(1.0f - {0})", "CLAMP01": "m_clamp01({0})", "MAX0": "vmax({0}, F0)",
}
_CL_BINARY = {
    "ADD": "({0} + {1})", "SUBTRACT": "({0} - {1})", "MULTIPLY": "({0} * {1})", "DIVIDE": "m_safe_div({0}, {1})",
    "POWER": "m_safe_pow({0}, {1})", "LOGARITHM": "m_safe_log({0}, {1})", "MINIMUM": "vmin({0}, {1})",
    "MAXIMUM": "vmax({0}, {1})", "LESS_THAN": "m_step({0} < {1})", "GREATER_THAN": "m_step({0} > {1})",
    "MODULO": "m_safe_mod({0}, {1})", "FLOORED_MODULO": "m_floored_mod({0}, {1})", "ARCTAN2": "atan2({0}, {1})",
    "SNAP": "m_snap({0}, {1})", "PINGPONG": "m_pingpong({0}, {1})",
}
_CL_TERNARY = {
    "MULTIPLY_ADD": "({0} * {1} + {2})", "COMPARE": "m_step(fabs({0} - {1}) <= vmax({2}, (vf)(1e-5f)))",
    "SMOOTH_MIN": "m_smooth_min({0}, {1}, {2})", "SMOOTH_MAX": "(-m_smooth_min(-{0}, -{1}, {2}))",
    "WRAP": "m_wrap({0}, {1}, {2})", "MIX": "({1} + ({2} - {1}) * {0})",
}


def _f(x: float) -> str:
    """A float literal OpenCL reads back exactly as the float32 nearest to ``x``."""
    x = float(np.float32(x))
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    if math.isnan(x):
        return "NAN"
    return f"{x!r}f" if "e" in repr(x) or "." in repr(x) else f"{x!r}.0f"


class ClProgram:
    """OpenCL C statements computing several trees from the sample's grid values.

    ``channels`` maps a grid name to (its first channel in the sample, ``(s)->c[i]``, its width: a
    vector grid has three).  :meth:`value` gives the expression (a variable name) of a tree's channel
    ``k``; :attr:`lines` the statements, each node once.

    ``constants``: where given, a list the material's numbers (its inputs' values, a ramp's stops) are
    appended to, read by the code as ``(k)[i]`` from the table the kernel is handed, not written into
    it: the code then depends on the tree's shape only, so editing a value (dragging a Density slider)
    changes the table and reuses the built kernel.  Without it they are literals.
    """

    def __init__(self, channels: dict[str, tuple[int, int]], constants: list[float] | None = None) -> None:
        self.channels = channels  # name -> (first channel, width)
        self.lines: list[str] = []
        self.constants = constants
        self._memo: dict[tuple, str] = {}
        self._count = 0

    def _number(self, x: float) -> str:
        """A material's number: a slot of the constants table, or a literal."""
        if self.constants is None:
            return _f(x)
        self.constants.append(float(np.float32(x)))
        return f"(k)[{len(self.constants) - 1}]"

    def _var(self, expr: str) -> str:
        name = f"m_e{self._count}"  # a prefix no kernel variable has
        self._count += 1
        self.lines.append(f"vf {name} = {expr};")
        return name

    def value(self, node, k: int = 0) -> str:
        """The expression of channel ``k`` of ``node`` (0 for a float)."""
        key = (node, k if node.width == 3 else 0)
        if key in self._memo:
            return self._memo[key]
        out = self._emit(node, k if node.width == 3 else 0)
        self._memo[key] = out
        return out

    def _emit(self, n, k: int) -> str:
        if isinstance(n, Const):
            return f"((vf)({self._number(n.value[k])}))"
        if isinstance(n, Grid):
            found = self.channels.get(n.name)
            if found is None:
                return "F0"
            first, width = found
            if width == 3 and n.width == 1:
                return self._var(f"((s)->c[{first}] + (s)->c[{first + 1}] + (s)->c[{first + 2}]) * (1.0f / 3.0f)")
            return f"(s)->c[{first + (k if width == 3 else 0)}]"
        if isinstance(n, Ramp):
            return self._ramp(n, k)
        o = n.op
        if o == "LUMINANCE":
            a = n.args[0]
            return self._var(" + ".join(f"{_f(w)} * {self.value(a, c)}" for c, w in enumerate(LUMINANCE)))
        if o == "AVERAGE":
            a = n.args[0]
            return self._var(f"({self.value(a, 0)} + {self.value(a, 1)} + {self.value(a, 2)}) * (1.0f / 3.0f)")
        if o.startswith("CHANNEL"):
            return self.value(n.args[0], int(o[-1]))
        if o == "COMBINE":
            return self.value(n.args[k], 0)
        if o == PER_VOXEL:
            return self.value(n.args[0], k)
        if o == "MAP_RANGE":
            args = [self.value(a, 0) for a in n.args[:6]]
            mode = int(n.args[6].value[0]) if isinstance(n.args[6], Const) else 0
            return self._var(f"m_map_range({', '.join(args)}, {mode}, {int(n.clamp)})")
        if o == "BLACKBODY":
            return self._var(f"m_blackbody({self.value(n.args[0], 0)}, {k})")
        args = [self.value(a, k) for a in n.args]
        table = _CL_UNARY if o in UNARY else _CL_BINARY if o in BINARY else _CL_TERNARY
        expr = table[o].format(*args)
        return self._var(f"m_clamp01({expr})" if n.clamp else expr)

    def _ramp(self, n: Ramp, k: int) -> str:
        fac = self.value(n.fac, 0)
        channel = k if n.output == "color" else 3
        t = self._memo.get(("ramp_t", fac))
        if t is None:
            t = self._var(f"m_clamp01({fac})")
            self._memo[("ramp_t", fac)] = t
        stops = n.stops
        acc = self._var(f"(vf)({self._number(stops[0][1][channel])})")
        for i in range(1, len(stops)):
            p0, p1 = stops[i - 1][0], stops[i][0]
            c = self._number(stops[i][1][channel])
            if n.interpolation == "CONSTANT" or p1 <= p0:
                w = f"m_step({t} >= {self._number(p1)})"
            else:
                w = f"m_clamp01(({t} - {self._number(p0)}) * {self._number(1.0 / (p1 - p0))})"
                if n.interpolation == "EASE":
                    w = f"m_ease({w})"
            acc = self._var(f"{acc} + ({c} - {acc}) * {w}")
        return acc
