"""Intel's CPU OpenCL runtime from PyPI, made visible to pyopencl beside PoCL.

``pip install intel-opencl-rt`` puts ``lib/libintelocl.so`` (with ``libimf``, ``libtbb`` and its
compiler beside it) into the environment, but the ICD file it installs
(``etc/OpenCL/vendors/intel-cpu.icd``) names a placeholder path
(``/opt/anaconda1anaconda2anaconda3/lib/...``) and sits where no ICD loader looks, so pyopencl
does not list the runtime.  :func:`enable` finds the library under ``sys.prefix`` and adds it to
``OCL_ICD_FILENAMES`` before pyopencl first lists platforms.

Why ``OCL_ICD_FILENAMES`` and not an ICD file of our own in ``OCL_ICD_VENDORS``: both loaders
pyopencl can sit on (ocl-icd, bundled in pyopencl's Linux wheels, and Khronos's) load the
libraries in ``OCL_ICD_FILENAMES`` *in addition to* the vendors folder, whereas ``OCL_ICD_VENDORS``
*replaces* ``/etc/OpenCL/vendors`` (a user's GPU drivers would vanish) and ocl-icd reads it as one
folder: a joined ``a:b`` is taken as one library name and then no platform is found at all
(checked with ``OCL_ICD_DEBUG=7``).  PoCL from ``pocl-binary-distribution`` is found through the
folder of the bundled loader itself (``pyopencl/.libs/pocl.icd``), which every setting keeps.
So nothing is written anywhere: the user's ``OCL_ICD_VENDORS`` is left as it is and a
``OCL_ICD_FILENAMES`` they set is joined, not replaced.

``libintelocl.so`` 2026.2 carries ``RUNPATH $ORIGIN``, so it finds ``libimf``/``libtbb`` beside
it without ``LD_LIBRARY_PATH``; an older wheel without it gets its siblings preloaded with
``RTLD_GLOBAL`` (the dynamic linker then reuses them by soname).  Every step that fails is
logged; a runtime that is not installed is simply not available.
"""

from __future__ import annotations

import ctypes
import logging
import os
import re
import sys
from collections.abc import MutableMapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

#: The platform name the runtime reports (``CL_PLATFORM_NAME``).
PLATFORM_NAME = "Intel(R) OpenCL"

#: The runtime's library: ``libintelocl.so`` or a versioned one (not ``libintelocl.so-gdb.py``).
_LIBRARY = re.compile(r"^libintelocl\.so(?:\.\d+)*$")

#: Libraries beside the runtime that it links against, preloaded where its RUNPATH does not find them.
_SIBLINGS = ("libtbb.so.12", "libimf.so", "libsvml.so", "libirng.so", "libintlc.so.5")

#: Where both ICD loaders read ``.icd`` files when ``OCL_ICD_VENDORS`` is not set.
SYSTEM_VENDORS = "/etc/OpenCL/vendors"


@dataclass
class RuntimeStatus:
    """What :func:`enable` found and did, for the results' device notes.

    Attributes
    ----------
    library : str or None
        The runtime library found under the prefix, ``None`` when it is not installed.
    enabled : bool
        Whether the ICD loader will list it (added now or already listed by the user's setup).
    how : str
        One line: how it was made visible, or why not.
    """

    library: str | None = None
    enabled: bool = False
    how: str = "not looked for yet"
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


#: The outcome of the first :func:`enable` of this process (the ICD loader reads its
#: environment once, when pyopencl first lists platforms, so later calls cannot change it).
STATUS = RuntimeStatus()
_done = False


def find_runtime(prefix: str | os.PathLike | None = None) -> Path | None:
    """The Intel CPU runtime library installed in the Python environment ``prefix``, or ``None``.

    Parameters
    ----------
    prefix : path, optional
        The environment's root; default ``sys.prefix`` (a venv's folder, where pip puts ``lib/``).

    Returns
    -------
    Path or None
        ``lib/libintelocl.so`` when it is there, else its newest versioned file.
    """
    lib = Path(sys.prefix if prefix is None else prefix) / "lib"
    try:
        names = [p.name for p in lib.iterdir() if _LIBRARY.match(p.name) and p.is_file()]
    except OSError:  # no lib/ folder (Windows venvs have Lib/): nothing installed here
        return None
    if not names:
        return None
    if "libintelocl.so" in names:  # the unversioned link is the name pip's wheel promises
        return lib / "libintelocl.so"
    return lib / max(names, key=lambda n: tuple(int(x) for x in n.split(".so")[1].split(".") if x))


def _split(value: str | None) -> list[str]:
    return [part for part in (value or "").split(os.pathsep) if part]


def already_listed(environ: MutableMapping[str, str]) -> str | None:
    """Where the ICD loader will already find an Intel CPU runtime, or ``None``.

    Looks in ``OCL_ICD_FILENAMES`` and in the ``.icd`` files of the vendors folder
    (``OCL_ICD_VENDORS`` or ``/etc/OpenCL/vendors``); an ICD file naming a path that does not exist
    (like the placeholder of the PyPI wheel) does not count.  Adding a runtime a second time would
    list its platform twice.
    """
    for name in _split(environ.get("OCL_ICD_FILENAMES")):
        if "libintelocl" in Path(name).name:
            return f"OCL_ICD_FILENAMES names {name}"
    vendors = Path(environ.get("OCL_ICD_VENDORS") or SYSTEM_VENDORS)
    try:
        icds = sorted(vendors.glob("*.icd")) if vendors.is_dir() else [vendors]
    except OSError:
        return None
    for icd in icds:
        try:
            named = icd.read_text(errors="replace").strip().splitlines()[0].strip() if icd.suffix == ".icd" else str(icd)
        except (OSError, IndexError):
            continue
        # a bare name is found by dlopen's search; a path must exist to load
        if "libintelocl" in Path(named).name and ("/" not in named or Path(named).exists()):
            return f"{icd} names {named}"
    return None


def environment_for(library: Path, environ: MutableMapping[str, str]) -> dict[str, str]:
    """The variables to set so the ICD loader lists ``library`` beside what it lists already.

    ``OCL_ICD_FILENAMES`` gets the library appended to the user's list; ``OCL_ICD_VENDORS`` is
    never touched (see the module's docstring for why).
    """
    names = _split(environ.get("OCL_ICD_FILENAMES"))
    if str(library) in names:
        return {}
    return {"OCL_ICD_FILENAMES": os.pathsep.join([*names, str(library)])}


def _loadable(library: Path) -> str | None:
    """``None`` when ``library`` loads in this process, else the loader's error.

    Its siblings are preloaded with ``RTLD_GLOBAL`` when a first try fails: a wheel whose
    library lacks ``RUNPATH $ORIGIN`` then still finds ``libimf``/``libtbb`` without
    ``LD_LIBRARY_PATH``, which must be set before the process starts to have any effect.
    """
    try:
        ctypes.CDLL(str(library))
        return None
    except OSError as exc:
        first = str(exc)
    for name in _SIBLINGS:
        path = library.parent / name
        if path.exists():
            try:
                ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
            except OSError as exc:
                log.info("Intel CPU OpenCL: preloading %s failed: %s", path, exc)
    try:
        ctypes.CDLL(str(library))
        return None
    except OSError as exc:
        return f"{first}; after preloading its libraries: {exc}"


def enable(prefix: str | os.PathLike | None = None, environ: MutableMapping[str, str] | None = None,
           *, check_load: bool = True) -> RuntimeStatus:
    """Make an Intel CPU runtime installed in ``prefix`` visible to the ICD loader.

    Call it before pyopencl first lists platforms (``devices.import_pyopencl`` does); the loader
    reads its environment then, once per process.

    Parameters
    ----------
    prefix : path, optional
        The Python environment to look in; default ``sys.prefix``.
    environ : mapping, optional
        The environment to change; default ``os.environ`` (tests pass a dict).
    check_load : bool
        Load the library first, so a broken install is logged with the loader's error rather than
        skipped without a word by the ICD loader (tests of the path logic on a fake file turn it off).

    Returns
    -------
    RuntimeStatus
        What was found and done; also kept in :data:`STATUS` when ``environ`` is ``os.environ``.
    """
    real = environ is None
    environ = os.environ if environ is None else environ
    status = RuntimeStatus()
    library = find_runtime(prefix)
    if library is None:
        status.how = "not installed in this Python environment (pip install intel-opencl-rt)"
        log.debug("Intel CPU OpenCL: %s", status.how)
    else:
        status.library = str(library)
        listed = already_listed(environ)
        error = None if listed or not check_load else _loadable(library)
        if listed:
            status.enabled, status.how = True, f"already listed: {listed}"
        elif error:
            status.how = f"{library} does not load, so it is not used: {error}"
            log.warning("Intel CPU OpenCL: %s", status.how)
        else:
            changes = environment_for(library, environ)
            environ.update(changes)
            status.enabled = True
            status.how = f"{library} added to OCL_ICD_FILENAMES" if changes else "already in OCL_ICD_FILENAMES"
            if environ.get("OCL_ICD_VENDORS"):
                status.notes.append(f"OCL_ICD_VENDORS={environ['OCL_ICD_VENDORS']} kept as the user set it")
            log.info("Intel CPU OpenCL: %s", status.how)
    if real:
        global STATUS
        STATUS = status
    return status


def enable_once() -> RuntimeStatus:
    """:func:`enable` on the process's own environment, the first time only; never raises.

    Returns
    -------
    RuntimeStatus
        The first call's outcome (later calls could not change what the loader already read).
    """
    global _done
    if not _done:
        _done = True
        if "pyopencl" in sys.modules:  # someone listed platforms first: the loader may have read its environment
            log.info("Intel CPU OpenCL: pyopencl was imported before Volray looked for the runtime; if its "
                     "platforms were listed already, Intel's runtime appears only in a new process")
        try:
            enable()
        except Exception as exc:  # noqa: BLE001 - a helper of device discovery must never break discovery
            STATUS.how = f"looking for it failed: {exc!r}"
            log.warning("Intel CPU OpenCL: %s", STATUS.how)
    return STATUS
