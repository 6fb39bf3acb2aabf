/* BVR: basic volume rendering. Every sample inside the box is sampled,
 * classified, shaded and composited; nothing is skipped. */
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
        Weight w = shade_packet(G, P, x, y, z, c, &k);
        shaded += COUNT(live);
        composite_packet(&acc, w, c, live);
        i = live ? i + 1 : i;
        live = MASK(i < k.n);
    }
    PACKET_EPILOGUE
}
