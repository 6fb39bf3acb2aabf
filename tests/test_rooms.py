"""The package's rooms: no import circles, each room of the core imports alone without bpy, and the
Blender layer reaches the core only through the rooms' own names.

The import graph is read from the source (every ``import`` and ``from ... import``, those inside
functions too), so an import done lazily to dodge a circle still counts as one.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ADDON = ROOT / "addon"
CORE_ROOMS = ("volumes", "look", "opencl", "render", "measure")
#: Which room may import which: the pipeline's order, from the file to the measured image.
ROOM_ORDER = ("errors", "volumes", "look", "opencl", "render", "measure", "cli")


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(ADDON.rglob("*.py")) if "__pycache__" not in p.parts}


def exported(package: str) -> set[str]:
    """The names in a package's ``__all__`` (none for a module or a package without one)."""
    init = ROOT / Path(*package.split(".")) / "__init__.py"
    if not init.exists():
        return set()
    for node in ast.parse(init.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return set(ast.literal_eval(node.value))
    return set()


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ``addon`` that ``name`` imports, wherever in the file the import stands."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # `from . import auto` names a module; `from .x import f` names something in x, and so does
            # a name that a package exports over its module of the same name (measure's `benchmark`)
            targets = [f"{stem}.{a.name}" if f"{stem}.{a.name}" in known and a.name not in exported(stem)
                       else stem for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:  # `import addon.core.render.renderer as r` -> the module
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                out.append(sorted(part))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def package_edges(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """The graph between packages: a module's imports, counted for the package that holds it.

    A package's own ``__init__`` re-exporting its modules is not an edge to itself."""
    def package(m: str) -> str:
        return m if (ROOT / Path(*m.split(".")) / "__init__.py").exists() else m.rpartition(".")[0]

    out: dict[str, set[str]] = {}
    for src, targets in edges.items():
        for t in targets:
            a, b = package(src), package(t)
            if a != b and not b.startswith(a + ".") and not a.startswith(b + "."):
                out.setdefault(a, set()).add(b)
    return out


def room_of(name: str) -> str | None:
    parts = name.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "core" else None


def test_the_import_graph_is_read_from_the_source():
    edges = graph()
    assert "addon.core.render.pool" in edges["addon.core.measure.benchmark"]  # a lazy import counts
    assert "addon.core.render.auto" in edges["addon.core.render.renderer"]  # `from . import auto`
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_itself_round_a_circle():
    assert cycles(graph()) == []


def test_no_package_imports_itself_round_a_circle():
    assert cycles(package_edges(graph())) == []


def test_the_core_rooms_import_in_the_pipelines_order():
    """A room imports only rooms before it: volumes know no transfer functions, the renderers no
    benchmark, and nothing in the core imports the command line."""
    rank = {room: i for i, room in enumerate(ROOM_ORDER)}
    wrong = []
    for src, targets in graph().items():
        a = room_of(src)
        if a is None or a not in rank:
            continue
        for t in targets:
            b = room_of(t)
            if b is not None and b in rank and rank[b] > rank[a]:
                wrong.append(f"{src} -> {t}")
    assert wrong == []


def test_the_core_never_imports_the_blender_layer():
    assert [f"{s} -> {t}" for s, ts in graph().items() if s.startswith("addon.core")
            for t in ts if t.startswith("addon.blender")] == []


@pytest.mark.parametrize("room", CORE_ROOMS)
def test_each_room_imports_alone_without_bpy(room):
    """A fresh interpreter with Blender's modules blocked imports the room first, before anything else."""
    code = ("import sys\n"
            "for name in ('bpy', '_bpy', 'bmesh', 'mathutils', 'gpu', 'bpy_extras', 'addon_utils'):\n"
            "    sys.modules[name] = None\n"
            f"sys.path.insert(0, {str(ROOT)!r})\n"
            f"import addon.core.{room} as room\n"
            "print(sorted(getattr(room, '__all__', [])))\n")
    proc = subprocess.run([sys.executable, "-c", code], check=False, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "bpy" not in proc.stderr


def test_the_blender_layer_reaches_the_core_through_the_rooms_names():
    """``addon.blender`` imports ``core.<room>`` (or ``core.errors``), never a module inside a room,
    so the core can move its modules without touching the Blender layer."""
    allowed = {"addon.core.errors", "addon.core.cli"} | {f"addon.core.{room}" for room in CORE_ROOMS}
    deep = sorted({f"{s} -> {t}" for s, ts in graph().items() if s.startswith("addon.blender")
                   for t in ts if t.startswith("addon.core") and t not in allowed})
    assert deep == []


def test_every_room_says_what_it_exports():
    for room in CORE_ROOMS:
        tree = ast.parse((ADDON / "core" / room / "__init__.py").read_text(encoding="utf-8"))
        assert ast.get_docstring(tree), room
        names = [n for n in tree.body if isinstance(n, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets)]
        assert names, f"addon/core/{room}/__init__.py has no __all__"
