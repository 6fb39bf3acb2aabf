#!/usr/bin/env bash
# Give a Python 3.11 environment Debian's OpenVDB Python module (pyopenvdb), for Blender 4.2 LTS: the
# bpy==4.2 wheel ships libopenvdb but no Python module for it, where Blender's own 4.2 builds bundle one.
# Debian bookworm's python3-openvdb is built for Python 3.11; it is installed with apt-get when missing
# (as root), and only its module is linked into the environment (a folder of its own on the path, so
# Debian's other packages stay out of it).
#
#   tools/pyopenvdb_debian.sh .venv42
set -euo pipefail
venv=${1:?usage: tools/pyopenvdb_debian.sh VENV}
find_module() { ls /usr/lib/python3/dist-packages/pyopenvdb.cpython-311-*.so 2>/dev/null | head -1 || true; }
module=$(find_module)
if [ -z "$module" ]; then
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
        echo "error: Blender 4.2's environment needs Debian's python3-openvdb (Python 3.11's pyopenvdb);" \
             "install it as root: apt-get install python3-openvdb" >&2
        exit 1
    fi
    apt-get install -y --no-install-recommends python3-openvdb || \
        { apt-get update && apt-get install -y --no-install-recommends python3-openvdb; }
    module=$(find_module)
    [ -n "$module" ] || { echo "error: python3-openvdb installed no Python 3.11 module" >&2; exit 1; }
fi
site=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
folder=$(cd "$venv" && pwd)/debian-openvdb
mkdir -p "$folder"
ln -sf "$module" "$folder/"
echo "$folder" > "$site/debian-openvdb.pth"
"$venv/bin/python" -c 'import pyopenvdb; print("pyopenvdb", pyopenvdb.__file__)'
