#!/usr/bin/env bash
# Print the path of a working Python X.Y (argument, e.g. 3.13): `pythonX.Y` on PATH first,
# then pyenv's installs.  Fails with a message naming the interpreter when there is none.
set -euo pipefail
want=${1:?usage: tools/find_python.sh X.Y}
candidates=("python$want")
pyenv_root=$(pyenv root 2>/dev/null || echo "${PYENV_ROOT:-$HOME/.pyenv}")
for p in "$pyenv_root"/versions/"$want"*/bin/python; do
    [ -x "$p" ] && candidates+=("$p")
done
check="import sys; v = '.'.join(map(str, sys.version_info[:2])); \
sys.exit(0 if v == '$want' else 1)"
for c in "${candidates[@]}"; do
    # A pyenv shim exists on PATH even when that version is not selected: run it to be sure.
    if "$c" -c "$check" >/dev/null 2>&1; then
        "$c" -c 'import sys; print(sys.executable)'
        exit 0
    fi
done
echo "error: Python $want not found (tried python$want on PATH and $pyenv_root/versions/$want*);" \
     "install it, e.g. 'pyenv install $want' or your system's python$want package" >&2
exit 1
