#!/usr/bin/env bash
# Inside the chroot: the viewport scenario under Xvfb, grabbing the X screen at each of its steps.
#   gui.sh OUT VOLUME      writes OUT/shot1.png (Rendered mode), OUT/shot2.png (the view orbited),
#                          their raw RGB twins (.rgb, for the checks) and OUT/log.txt
set -uo pipefail
OUT="$1"
VOLUME="$2"
mkdir -p "$OUT"
rm -f "$OUT"/step* "$OUT"/go* "$OUT"/failed "$OUT"/shot*
export DISPLAY=:77
Xvfb :77 -screen 0 1600x900x24 >/dev/null 2>&1 &
XVFB=$!
trap 'kill $BLENDER $XVFB 2>/dev/null' EXIT
sleep 2
blender --python /repo/tests/real_blender/viewport_scenario.py -- "$OUT" "$VOLUME" >"$OUT/blender.log" 2>&1 &
BLENDER=$!
wait_for() {  # wait_for FILE SECONDS
    for _ in $(seq "$2"); do
        [ -f "$1" ] && return 0
        [ -f "$OUT/failed" ] && return 1
        sleep 1
    done
    return 1
}
grab() {  # grab NAME: the whole X screen, and its pixels for the checks
    import -window root "$OUT/$1.png"
    convert "$OUT/$1.png" -depth 8 "rgb:$OUT/$1.rgb"
}
wait_for "$OUT/step1" 90 || { echo "gui: step 1 never came"; cat "$OUT/log.txt" 2>/dev/null; exit 1; }
xdotool mousemove 800 300 click 1 key Escape  # the splash screen
sleep 8  # the coarse frame, the rest, the refined frame (software OpenGL and PoCL in the chroot)
grab shot1
touch "$OUT/go1"
wait_for "$OUT/step2" 60 || { echo "gui: step 2 never came"; exit 1; }
sleep 8
grab shot2
touch "$OUT/go2"
for _ in $(seq 20); do kill -0 $BLENDER 2>/dev/null || break; sleep 1; done
cat "$OUT/log.txt"
