/* ESS: BVR that jumps over bricks whose value range is invisible under the
 * transfer function (visible[] is derived on the host from min/max per brick),
 * its rays cut first to the box the visible bricks fill (clip_packet). */
#include "lanes.h"

__kernel void render(KERNEL_ARGS)
{
    PACKET_PROLOGUE
    i = clip_packet(P, &k);
    vi live = MASK(i < k.n);
    while (any_lane(live)) {
        PACKET_POINTS
        Region r;
        vi seen = region_packet(G, P, visible, x, y, z, &r);
        vi skip = live & MASK(seen == 0);
        if (any_lane(skip)) {
            i = skip_packet(P, &k, &r, i, skip);
            skipped += COUNT(skip);
        }
        vi work = live & ~skip;
        if (any_lane(work)) {
            Sample s = sample_packet(G, P, x, y, z);
            Colour c = classify_packet(lut, P, s);
            taken += COUNT(work);
            Weight w = shade_packet(G, P, x, y, z, c, &k);
            shaded += COUNT(work);
            composite_packet(&acc, w, c, work);
            i = work ? i + 1 : i;
        }
        live = MASK(i < k.n);
    }
    PACKET_EPILOGUE
}
