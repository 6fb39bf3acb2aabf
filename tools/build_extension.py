"""Build Volray's extension zips with Blender's own tool, one per platform.

Steps: download the wheels pinned in ``requirements-extension.txt`` (cp311 and cp313, for each
platform) into ``wheels/``; make the manifest's ``wheels`` list match them; run the ``bl_pkg`` CLI
shipped inside the ``bpy`` module (``build --split-platforms``), then ``validate`` each zip.

    python tools/build_extension.py                       # make extension: all platforms -> dist/
    python tools/build_extension.py --platform linux-x64 --output-dir /tmp/zips
    python tools/build_extension.py --check               # offline: manifest list == pins

The pins are the one source of truth: the manifest list is generated from them (``--frozen``
refuses to rewrite it and fails instead), and every dependency of a bundled wheel must be pinned
too, except the modules Blender ships (numpy).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from email.parser import Parser
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.tags import Tag, compatible_tags, cpython_tags, mac_platforms
from packaging.utils import canonicalize_name, parse_wheel_filename

ROOT = Path(__file__).resolve().parents[1]
PINS_FILE = ROOT / "requirements-extension.txt"
MANIFEST = ROOT / "blender_manifest.toml"
WHEEL_DIR = ROOT / "wheels"
DIST_DIR = ROOT / "dist"

# Python versions embedded by the Blender releases we support: 4.2 LTS-5.0 and 5.1+.
PYTHONS = ((3, 11), (3, 13))
# Modules Blender bundles itself; a wheel of these would shadow or clash with Blender's.
BLENDER_PROVIDED = {"numpy"}
# Wheel platform tags accepted per Blender platform, best first.  Blender 4.2+ needs glibc 2.28
# on Linux and macOS 11 on Mac, so nothing newer than those may be bundled.
WHEEL_PLATFORMS = {
    "linux-x64": [f"manylinux_2_{m}_x86_64" for m in range(28, 16, -1)]
    + ["manylinux2014_x86_64", "manylinux2010_x86_64", "manylinux1_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-x64": list(mac_platforms((11, 0), "x86_64")),
    "macos-arm64": list(mac_platforms((11, 0), "arm64")),
}
# Marker values per Blender platform, to evaluate the wheels' Requires-Dist.
MARKER_ENV = {
    "linux-x64": {"sys_platform": "linux", "platform_system": "Linux", "os_name": "posix",
                  "platform_machine": "x86_64"},
    "windows-x64": {"sys_platform": "win32", "platform_system": "Windows", "os_name": "nt",
                    "platform_machine": "AMD64"},
    "macos-x64": {"sys_platform": "darwin", "platform_system": "Darwin", "os_name": "posix",
                  "platform_machine": "x86_64"},
    "macos-arm64": {"sys_platform": "darwin", "platform_system": "Darwin", "os_name": "posix",
                    "platform_machine": "arm64"},
}
# A guard against bundling something big by accident: each zip is about 8 MiB.
MAX_ZIP_MB = 40

WHEELS_BLOCK = re.compile(r"^wheels = \[\n.*?^\]\n", re.MULTILINE | re.DOTALL)
PLATFORMS_LINE = re.compile(r"^platforms = \[.*\]\n", re.MULTILINE)


class BuildError(Exception):
    """The extension could not be built or failed a check."""


class DownloadError(BuildError):
    """pip could not download a pinned wheel (no network, or no such wheel)."""


# ----------------------------------------------------------------------------------------------
# Pins and wheel selection


def read_pins(path: Path = PINS_FILE) -> dict[str, str]:
    """Map canonical project name to its exact pinned version."""
    pins: dict[str, str] = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        req = Requirement(line)
        spec = list(req.specifier)
        if len(spec) != 1 or spec[0].operator != "==":
            raise BuildError(f"{path.name}: {line!r} must pin one exact version (name==X)")
        pins[canonicalize_name(req.name)] = spec[0].version
    return pins


def supported_tags(platform: str, python: tuple[int, int]) -> list[Tag]:
    """Wheel tags a CPython ``python`` on Blender ``platform`` accepts, best first."""
    plats = WHEEL_PLATFORMS[platform]
    interp = f"cp{python[0]}{python[1]}"
    return [*cpython_tags(python, abis=[interp], platforms=plats),
            *compatible_tags(python, interp, plats)]


def select_wheels(
    names: list[str], pins: dict[str, str], platform: str, python: tuple[int, int],
    prefer: set[str] = frozenset(),
) -> tuple[dict[str, str], list[str]]:
    """Pick one wheel file name per pin for (platform, python) from ``names``.

    Returns ``({project: file name}, [projects with no compatible wheel])``.  Names in ``prefer``
    (the manifest's list) win ties, so a stale extra file in ``wheels/`` changes nothing.
    """
    rank = {tag: i for i, tag in enumerate(supported_tags(platform, python))}
    best: dict[str, tuple[tuple[bool, int], str]] = {}
    for filename in names:
        try:
            name, version, _build, tags = parse_wheel_filename(filename)
        except ValueError:
            continue
        if pins.get(name) != str(version):
            continue
        ranks = [rank[t] for t in tags if t in rank]
        if not ranks:
            continue
        key = (filename not in prefer, min(ranks))
        if name not in best or key < best[name][0]:
            best[name] = (key, filename)
    chosen = {name: item[1] for name, item in best.items()}
    return chosen, sorted(set(pins) - set(chosen))


def check_dependencies(
    wheel_dir: Path, chosen: dict[str, str], pins: dict[str, str], platform: str,
    python: tuple[int, int],
) -> None:
    """Every Requires-Dist of a chosen wheel is pinned (and satisfied) or Blender's own."""
    env = default_environment()
    env.update(MARKER_ENV[platform], extra="", implementation_name="cpython",
               platform_python_implementation="CPython",
               python_version=f"{python[0]}.{python[1]}",
               python_full_version=f"{python[0]}.{python[1]}.0")
    for project, filename in sorted(chosen.items()):
        with zipfile.ZipFile(wheel_dir / filename) as zf:
            meta_name = next(n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))
            meta = Parser().parsestr(zf.read(meta_name).decode("utf-8"))
        for text in meta.get_all("Requires-Dist") or []:
            req = Requirement(text)
            if req.marker is not None and not req.marker.evaluate(env):
                continue
            dep = canonicalize_name(req.name)
            if dep in BLENDER_PROVIDED:
                continue
            if dep not in pins:
                raise BuildError(f"{filename} needs {text!r} ({platform}, Python "
                                 f"{python[0]}.{python[1]}): pin it in {PINS_FILE.name}")
            if not req.specifier.contains(pins[dep], prereleases=True):
                raise BuildError(f"{filename} needs {text!r} but {PINS_FILE.name} pins "
                                 f"{dep}=={pins[dep]}")


def pip_download(wheel_dir: Path, platform: str, python: tuple[int, int]) -> None:
    """Download every pinned wheel for (platform, python); files already there are kept."""
    interp = f"cp{python[0]}{python[1]}"
    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:",
           "--no-deps", "--dest", str(wheel_dir), "--implementation", "cp",
           "--python-version", f"{python[0]}.{python[1]}", "--abi", interp]
    for tag in WHEEL_PLATFORMS[platform]:
        cmd += ["--platform", tag]
    cmd += ["-r", str(PINS_FILE)]
    print(f"downloading wheels for {platform} {interp}", flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise DownloadError(f"pip download for {platform} {interp} failed:\n"
                            f"{proc.stdout[-2000:]}{proc.stderr[-2000:]}")


def resolve_wheels(
    platforms: list[str], wheel_dir: Path, prefer: set[str], download: bool = True,
) -> list[str]:
    """The sorted wheel file names for ``platforms``, downloading what ``wheel_dir`` lacks."""
    pins = read_pins()
    wheel_dir.mkdir(parents=True, exist_ok=True)
    result: set[str] = set()
    for platform in platforms:
        for python in PYTHONS:
            names = os.listdir(wheel_dir)
            chosen, missing = select_wheels(names, pins, platform, python, prefer)
            if missing and download:
                pip_download(wheel_dir, platform, python)
                chosen, missing = select_wheels(os.listdir(wheel_dir), pins, platform, python,
                                                prefer)
            if missing:
                raise DownloadError(f"no wheel for {', '.join(missing)} on {platform} "
                                    f"cp{python[0]}{python[1]} in {wheel_dir}")
            check_dependencies(wheel_dir, chosen, pins, platform, python)
            result.update(chosen.values())
    return sorted(result)


# ----------------------------------------------------------------------------------------------
# Manifest


def read_manifest(path: Path = MANIFEST) -> dict:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def manifest_wheel_names(path: Path = MANIFEST) -> list[str]:
    """File names in the manifest's ``wheels`` list (which uses ``./wheels/NAME``)."""
    return [w.rsplit("/", 1)[-1] for w in read_manifest(path).get("wheels", [])]


def render_wheels(names: list[str]) -> str:
    return "wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in names) + "]\n"


def rewrite_manifest(text: str, wheels: list[str], platforms: list[str] | None = None) -> str:
    if not WHEELS_BLOCK.search(text):
        raise BuildError("blender_manifest.toml has no multi-line `wheels = [` ... `]` block")
    text = WHEELS_BLOCK.sub(lambda _m: render_wheels(wheels), text, count=1)
    if platforms is not None:
        plats = ", ".join(f'"{p}"' for p in platforms)
        text = PLATFORMS_LINE.sub(lambda _m: f"platforms = [{plats}]\n", text, count=1)
    return text


def check_manifest(path: Path = MANIFEST) -> list[str]:
    """Offline check that the manifest lists exactly one wheel per pin per platform and Python.

    Returns the list of problems (empty when consistent).
    """
    pins = read_pins()
    manifest = read_manifest(path)
    names = manifest_wheel_names(path)
    problems = []
    unknown = set(WHEEL_PLATFORMS)
    for platform in manifest.get("platforms", []):
        if platform not in unknown:
            problems.append(f"platform {platform!r} has no wheel tags in {Path(__file__).name}")
    used: set[str] = set()
    for platform in manifest.get("platforms", []):
        if platform not in WHEEL_PLATFORMS:
            continue
        for python in PYTHONS:
            chosen, missing = select_wheels(names, pins, platform, python, set(names))
            used.update(chosen.values())
            for project in missing:
                problems.append(f"no {project}=={pins[project]} wheel for {platform} "
                                f"cp{python[0]}{python[1]}")
    for name in sorted(set(names) - used):
        problems.append(f"{name} matches no pin, platform and Python version")
    if len(set(names)) != len(names):
        problems.append("duplicate entries in the wheels list")
    return problems


# ----------------------------------------------------------------------------------------------
# Blender's tool


def blender_ext_paths() -> tuple[Path, Path]:
    """(``blender_ext.py``, ``tags.py``) from the installed ``bpy`` module, without importing it."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.origin:
        raise BuildError("the bpy module is not installed in this Python: run `make setup`")
    bpy_dir = Path(spec.origin).parent
    clis = sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not clis:
        raise BuildError(f"no bl_pkg/cli/blender_ext.py under {bpy_dir}")
    cli = clis[-1]
    tags = cli.parents[3] / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    return cli, tags


def run_blender_ext(*args: str) -> str:
    cli, tags = blender_ext_paths()
    proc = subprocess.run([sys.executable, str(cli), *args, f"--valid-tags={tags}"],
                          capture_output=True, text=True, check=False)
    out = proc.stdout + proc.stderr
    if proc.returncode != 0 or "FATAL_ERROR" in out:
        raise BuildError(f"blender_ext {args[0]} failed:\n{out}")
    return out


def validate(path: Path) -> None:
    """Blender's checks of a zip, or of a source folder's manifest (wheel files not needed)."""
    run_blender_ext("validate", str(path))


def _staging_tree(tmp: Path, wheels: list[str], platforms: list[str]) -> Path:
    """A copy of the source tree whose manifest names only ``platforms`` and their wheels."""
    src = tmp / "src"

    def ignore(folder: str, names: list[str]) -> set[str]:
        # Caches are skipped (other processes may be rewriting them); canaries below stand in.
        skip = {n for n in names if n == "__pycache__" or n.endswith(".pyc")}
        if Path(folder) == ROOT:
            skip |= {n for n in names
                     if n.startswith(".") or n in {"wheels", "dist", "out", "build"}}
        return skip

    shutil.copytree(ROOT, src, symlinks=True, ignore=ignore)
    # Files the exclude patterns must keep out of the zip, whatever the checkout holds.
    for canary in ("addon/__pycache__/canary.cpython-311.pyc", ".canary/file", "tests/canary.py"):
        (src / canary).parent.mkdir(parents=True, exist_ok=True)
        (src / canary).write_text("")
    (src / "wheels").symlink_to(WHEEL_DIR, target_is_directory=True)
    text = rewrite_manifest(MANIFEST.read_text(), wheels, platforms)
    (src / "blender_manifest.toml").write_text(text)
    return src


def build(
    platforms: list[str] | None = None,
    output_dir: Path = DIST_DIR,
    frozen: bool = False,
    max_mb: float = MAX_ZIP_MB,
) -> list[Path]:
    """Download, sync the manifest, build and validate; returns the zips, one per platform."""
    manifest = read_manifest()
    all_platforms = manifest["platforms"]
    platforms = list(platforms or all_platforms)
    if unknown := sorted(set(platforms) - set(all_platforms)):
        raise BuildError(f"platforms {unknown} are not in the manifest {all_platforms}")
    listed = manifest_wheel_names()
    if frozen and (problems := check_manifest()):
        raise BuildError("manifest wheels disagree with the pins:\n  " + "\n  ".join(problems))

    wheels = resolve_wheels(platforms, WHEEL_DIR, set(listed))
    if set(platforms) == set(all_platforms):
        if wheels != sorted(listed):
            if frozen:
                raise BuildError("the downloaded wheels differ from the manifest list: "
                                 "run `make extension` and commit blender_manifest.toml")
            MANIFEST.write_text(rewrite_manifest(MANIFEST.read_text(), wheels))
            print(f"updated the wheels list in {MANIFEST.name} ({len(wheels)} wheels)")
    elif not set(wheels) <= set(listed):
        raise BuildError("the downloaded wheels are not in the manifest list: "
                         "run `make extension` and commit blender_manifest.toml")

    output_dir = Path(output_dir).resolve()
    output_dir.mkdir(parents=True, exist_ok=True)
    version = manifest["version"]
    zips = [output_dir / f"{manifest['id']}-{version}-{p.replace('-', '_')}.zip"
            for p in platforms]
    with tempfile.TemporaryDirectory(prefix="volray-build-") as tmp:
        source = ROOT if set(platforms) == set(all_platforms) else _staging_tree(Path(tmp), wheels,
                                                                        platforms)
        run_blender_ext("build", f"--source-dir={source}", f"--output-dir={output_dir}",
                        "--split-platforms")
    for zip_path in zips:
        if not zip_path.is_file():
            raise BuildError(f"blender_ext did not write {zip_path}")
        validate(zip_path)
        size_mb = zip_path.stat().st_size / 2**20
        print(f"{zip_path}  {size_mb:.1f} MiB")
        if size_mb > max_mb:
            raise BuildError(f"{zip_path.name} is {size_mb:.0f} MiB, over the {max_mb} MiB guard")
    return zips


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--platform", action="append", dest="platforms",
                        help="build only this platform (repeatable); default: all in the manifest")
    parser.add_argument("--output-dir", type=Path, default=DIST_DIR)
    parser.add_argument("--frozen", action="store_true",
                        help="fail instead of rewriting the manifest's wheels list")
    parser.add_argument("--check", action="store_true",
                        help="only check the manifest's wheels list against the pins (offline)")
    parser.add_argument("--download-only", action="store_true",
                        help="download the wheels and sync the manifest list, build nothing")
    args = parser.parse_args(argv)
    try:
        if args.check:
            problems = check_manifest()
            for problem in problems:
                print(f"error: {problem}", file=sys.stderr)
            if not problems:
                print(f"{MANIFEST.name}: wheels list matches {PINS_FILE.name}")
            return 1 if problems else 0
        if args.download_only:
            wheels = resolve_wheels(read_manifest()["platforms"], WHEEL_DIR,
                                    set(manifest_wheel_names()))
            if wheels != sorted(manifest_wheel_names()) and not args.frozen:
                MANIFEST.write_text(rewrite_manifest(MANIFEST.read_text(), wheels))
                print(f"updated the wheels list in {MANIFEST.name} ({len(wheels)} wheels)")
            return 0
        build(args.platforms, args.output_dir, frozen=args.frozen)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
