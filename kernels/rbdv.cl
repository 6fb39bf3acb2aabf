/* TVS: transparent voxel skipping, with branch distribution (RBDV, Figure 9b):
 * a transparent sample skips shading, and compositing is factored out. */
#include "lanes.h"

__kernel void render(KERNEL_ARGS)
{
    PACKET_PROLOGUE
    vi live = MASK(i < k.n);
    while (any_lane(live)) {
        PACKET_POINTS
        Sample s = sample_packet(G, P, x, y, z);
        Colour c = classify_packet(lut, P, s);
        taken += COUNT(live);
        vi lit = live & MASK(VISIBLE_P(s, c));
        Weight w;
        if (any_lane(lit)) {
            w = keep_weight(shade_packet(G, P, x, y, z, c, &k), lit);
            shaded += COUNT(lit);
        } else {
            w = no_weight();
        }
        composite_packet(&acc, w, c, live);
        i = live ? i + 1 : i;
        live = MASK(i < k.n);
    }
    PACKET_EPILOGUE
}
