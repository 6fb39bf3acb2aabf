# Sourced by gui.sh and material_gui.sh (inside the chroot): an X server and Blender's GUI on it.
#   start_gui DISPLAY SCRIPT OUT ARGS...   starts Xvfb (1600x900) on DISPLAY and `blender --python SCRIPT -- OUT ARGS`
#                                          in the background (its output in OUT/blender.log), both killed at exit
start_gui() {
    local display="$1" script="$2" out="$3"
    shift 3
    export DISPLAY="$display"
    Xvfb "$display" -screen 0 1600x900x24 >/dev/null 2>&1 &
    XVFB=$!
    trap 'kill $BLENDER $XVFB 2>/dev/null' EXIT
    sleep 2
    blender --python "$script" -- "$out" "$@" >"$out/blender.log" 2>&1 &
    BLENDER=$!
}
