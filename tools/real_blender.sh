#!/usr/bin/env bash
# A real Blender binary for the tests: Debian trixie's Blender 4.3.2 in a chroot (docs: ../shared/docs/real-blender.md).
#
#   tools/real_blender.sh ensure            build the chroot once (about 2 minutes, 2.3 GB), reuse it after
#   tools/real_blender.sh run CMD...        run CMD in the chroot with the repository at /repo (read-only),
#                                           ../shared at /shared (when present) and $VOLRAY_BLENDER_OUT at /out
#   tools/real_blender.sh mirror            print the Debian mirror debootstrap would use
#
# The mirror is the one this machine's apt uses: the first `deb` source of Debian's main archive in
# /etc/apt/sources.list and /etc/apt/sources.list.d/*.list (one-line form) or *.sources (deb822 form),
# skipping the security, updates and backports suites; $VOLRAY_DEBIAN_MIRROR overrides it.  No host is
# written here.
#
# The chroot lives outside the repository, in $VOLRAY_BLENDER_ROOT (default ~/.cache/volray/blender-trixie).
# Every mount made by `run` is undone when it returns, whether CMD succeeded or not (a trap).  Needs root
# (chroot, mount) and, the first time, Debian's package mirror (debootstrap).
set -euo pipefail

ROOT="${VOLRAY_BLENDER_ROOT:-$HOME/.cache/volray/blender-trixie}"
REPO="$(cd "$(dirname "$0")/.." && pwd)"
SHARED="$(cd "$REPO/.." && pwd)/shared"
OUT="${VOLRAY_BLENDER_OUT:-$REPO/out/test-blender}"
PACKAGES=blender,xvfb,xauth,x11-utils,xdotool,imagemagick,python3-numpy,pocl-opencl-icd,python3-openvdb

APT_ETC="${VOLRAY_APT_ETC:-/etc/apt}"   # tests point this at a folder of their own sources

die() { echo "real_blender: $*" >&2; exit 2; }

# The URIs of `deb` sources as apt reads them, one "URI SUITE..." line each, in apt's order: sources.list,
# then sources.list.d/ by name (.list one-line entries, .sources deb822 stanzas; disabled ones skipped).
apt_sources() {
    local f
    for f in "$APT_ETC/sources.list" "$APT_ETC"/sources.list.d/*; do
        [ -f "$f" ] || continue
        case "$f" in
            *.list|*/sources.list)
                # deb [options] URI SUITE COMPONENT...
                sed -e '/^[[:space:]]*#/d' -e 's/[[:space:]]#.*//' "$f" | awk '$1 == "deb" { i = 2; if ($2 ~ /^\[/) { while (i <= NF && $i !~ /\]$/) i++; i++ }
                                                     if (i + 1 <= NF) print $i, $(i + 1) }' ;;
            *.sources)
                # stanzas of "Field: value" lines separated by blank lines (comment lines are not blank)
                sed -e '/^[[:space:]]*#/d' -e 's/[[:space:]]#.*//' "$f" | awk '
                    function flush() { if (types ~ /(^| )deb( |$)/ && enabled !~ /^[Nn]o/) { n = split(uris, u, " ");
                                           for (k = 1; k <= n; k++) print u[k], suites }
                                       types = uris = suites = ""; enabled = "yes" }
                    BEGIN { enabled = "yes" }
                    /^[ \t]*$/ { flush(); next }
                    { key = tolower($1); sub(/^[^:]*:[ \t]*/, ""); }
                    key == "types:" { types = $0 } key == "uris:" { uris = $0 }
                    key == "suites:" { suites = $0 } key == "enabled:" { enabled = $0 }
                    END { flush() }' ;;
        esac
    done
}

# Debian's main archive among them: a suite that is not -security, -updates or -backports.
debian_mirror() {
    if [ -n "${VOLRAY_DEBIAN_MIRROR:-}" ]; then
        echo "$VOLRAY_DEBIAN_MIRROR"
        return 0
    fi
    local uri suites suite
    while read -r uri suites; do
        for suite in $suites; do
            case "$suite" in
                *-security|*/updates|*-updates|*-backports|*-proposed-updates) ;;
                *) echo "${uri%/}"; return 0 ;;
            esac
        done
    done < <(apt_sources)
    return 1
}

ensure() {
    [ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot, mount); run as root or skip make test-blender"
    if [ -x "$ROOT/usr/bin/blender" ]; then
        return 0
    fi
    if ! command -v debootstrap >/dev/null; then
        apt-get install -y --no-install-recommends debootstrap >/dev/null 2>&1 || \
            { apt-get update >/dev/null && apt-get install -y --no-install-recommends debootstrap >/dev/null; }
    fi
    local mirror
    mirror=$(debian_mirror) || die "no Debian archive among apt's sources in $APT_ETC: set VOLRAY_DEBIAN_MIRROR"
    local build="$ROOT.partial"
    rm -rf "$build"
    mkdir -p "$(dirname "$ROOT")"
    echo "real_blender: building $ROOT with debootstrap from $mirror (Blender 4.3.2, Xvfb, PoCL, pyopenvdb)"
    debootstrap --variant=minbase --include="$PACKAGES" trixie "$build" "$mirror" >"$build.log" 2>&1 \
        || { tail -20 "$build.log" >&2; die "debootstrap failed (log: $build.log)"; }
    mv "$build" "$ROOT"   # only a complete chroot gets the final name
    rm -f "$build.log"
}

MOUNTED=()
unmount_all() {
    local i
    for ((i = ${#MOUNTED[@]} - 1; i >= 0; i--)); do
        umount -l "${MOUNTED[$i]}" 2>/dev/null || true
    done
    MOUNTED=()
}

bind() {  # bind SRC DEST [ro]
    mkdir -p "$2"
    mount --bind "$1" "$2"
    MOUNTED+=("$2")
    if [ "${3:-}" = ro ]; then
        mount -o remount,bind,ro "$2"
    fi
}

run() {
    ensure
    trap unmount_all EXIT INT TERM
    mkdir -p "$OUT"
    mount -t proc proc "$ROOT/proc" && MOUNTED+=("$ROOT/proc")
    mount -t sysfs sys "$ROOT/sys" && MOUNTED+=("$ROOT/sys")
    bind /dev "$ROOT/dev"
    bind /dev/pts "$ROOT/dev/pts"
    bind "$REPO" "$ROOT/repo" ro
    bind "$OUT" "$ROOT/out"
    if [ -d "$SHARED" ]; then
        bind "$SHARED" "$ROOT/shared" ro
    fi
    local status=0
    chroot "$ROOT" /usr/bin/env -i HOME=/tmp/volray-home PATH=/usr/local/bin:/usr/bin:/bin LANG=C.UTF-8 "$@" || status=$?
    unmount_all
    trap - EXIT INT TERM
    return $status
}

case "${1:-}" in
    ensure) ensure ;;
    run) shift; [ $# -gt 0 ] || die "run needs a command"; run "$@" ;;
    mirror) debian_mirror || die "no Debian archive among apt's sources in $APT_ETC" ;;
    *) die "usage: $0 ensure | run CMD... | mirror" ;;
esac
