#!/usr/bin/env bash
# Inside the chroot: the GUI scenario (viewport_scenario.py) under Xvfb, clicking and grabbing the X screen.
#   gui.sh OUT VOLUME      writes OUT/shot1.png (the Volray sidebar, Rendered mode), OUT/shot2.png (the view
#                          orbited), OUT/shot3.png (the Image Editor with an image and the results table),
#                          their raw RGB twins (.rgb, for the checks) and OUT/log.txt
set -uo pipefail
OUT="$1"
VOLUME="$2"
mkdir -p "$OUT"
rm -f "$OUT"/step* "$OUT"/go* "$OUT"/failed "$OUT"/shot* "$OUT"/category "$OUT"/region*.json "$OUT"/log.txt
. /repo/tests/real_blender/xvfb_blender.sh
start_gui :77 /repo/tests/real_blender/viewport_scenario.py "$OUT" "$VOLUME"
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
open_volray_tab() {  # open_volray_tab REGIONS.json: click down the sidebar's tab strip until the Volray tab is open
    local x top bottom y
    read -r x top bottom < <(python3 -c 'import json, sys; s = json.load(open(sys.argv[1]))["sidebar"]
print(s["x"] + s["width"] - 10, s["y"] + 4, s["y"] + s["height"] - 4)' "$1")
    for ((y = top; y < bottom; y += 12)); do
        [ "$(cat "$OUT/category" 2>/dev/null)" = Volray ] && { echo "gui: Volray tab open (clicked at $x,$y)" >>"$OUT/log.txt"; return 0; }
        xdotool mousemove "$x" "$y" click 1
        sleep 0.4
    done
    [ "$(cat "$OUT/category" 2>/dev/null)" = Volray ] || { echo "gui: no Volray tab in the sidebar" >>"$OUT/log.txt"; return 1; }
}
wait_for "$OUT/step1" 90 || { echo "gui: step 1 never came"; cat "$OUT/log.txt" 2>/dev/null; exit 1; }
xdotool mousemove 800 300 click 1 key Escape  # the splash screen
sleep 1
open_volray_tab "$OUT/region1.json"
xdotool mousemove 600 450  # off the sidebar: no tooltip in the picture
sleep 8  # the coarse frame, the rest, the refined frame (software OpenGL and PoCL in the chroot)
grab shot1
touch "$OUT/go1"
wait_for "$OUT/step2" 60 || { echo "gui: step 2 never came"; cat "$OUT/log.txt"; exit 1; }
sleep 8
grab shot2
touch "$OUT/go2"
wait_for "$OUT/step3" 180 || { echo "gui: step 3 never came"; cat "$OUT/log.txt"; exit 1; }
sleep 1
open_volray_tab "$OUT/region3.json"
xdotool mousemove 600 450
sleep 2
grab shot3
touch "$OUT/go3"
for _ in $(seq 20); do kill -0 $BLENDER 2>/dev/null || break; sleep 1; done
cat "$OUT/log.txt"
