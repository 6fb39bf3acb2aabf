/* TVS: transparent voxel skipping, as the thesis's Figure 9a writes it:
 * a transparent sample skips shading, and each branch composites. */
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
            w = shade_packet(G, P, x, y, z, c, &k);
            shaded += COUNT(lit);
            composite_packet(&acc, w, c, lit);
        }
        if (any_lane(live & ~lit)) {
            w = no_weight();
            composite_packet(&acc, w, c, live & ~lit);
        }
        i = live ? i + 1 : i;
        live = MASK(i < k.n);
    }
    PACKET_EPILOGUE
}
