#!/usr/bin/env bash
# Inside the chroot: the material scenario (material_scenario.py) under Xvfb, grabbing the X screen.
#   material_gui.sh OUT VDB   writes OUT/cycles.{exr,png} and OUT/volray.{exr,png} (F12 by each engine),
#                             OUT/shot.png (Volray's Rendered viewport beside Cycles' F12), its raw RGB
#                             twin OUT/shot.rgb, OUT/regions.json and OUT/log.txt
set -uo pipefail
OUT="$1"
VDB="$2"
mkdir -p "$OUT"
rm -f "$OUT"/step* "$OUT"/go* "$OUT"/failed "$OUT"/shot* "$OUT"/regions.json "$OUT"/log.txt "$OUT"/*.exr "$OUT"/*.png
. /repo/tests/real_blender/xvfb_blender.sh
start_gui :78 /repo/tests/real_blender/material_scenario.py "$OUT" "$VDB"
for _ in $(seq 300); do  # both F12 renders first: Cycles takes a while on two cores
    [ -f "$OUT/step1" ] || [ -f "$OUT/failed" ] && break
    sleep 1
done
[ -f "$OUT/step1" ] || { echo "gui: step 1 never came"; cat "$OUT/log.txt" 2>/dev/null; exit 1; }
xdotool mousemove 800 300 click 1 key Escape  # the splash screen
xdotool mousemove 1590 890  # off the areas: no tooltip in the picture
sleep 10  # the viewport's coarse frame, then its refined one (software OpenGL and PoCL in the chroot)
import -window root "$OUT/shot.png"
convert "$OUT/shot.png" -depth 8 "rgb:$OUT/shot.rgb"
touch "$OUT/go1"
for _ in $(seq 20); do kill -0 $BLENDER 2>/dev/null || break; sleep 1; done
cat "$OUT/log.txt"
