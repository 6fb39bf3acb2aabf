/* DELAY: RBDV with iteration delaying, the thesis's first future-work item.
 * In RBDV a packet runs the shading branch whenever any lane wants it, and the
 * other lanes wait masked.  Here a lane whose sample is visible holds it (it
 * does not advance) while the other lanes keep sampling; the branch runs once
 * DELAY_LANES lanes hold a sample, or when no lane can go on without it.  Each
 * lane still composites its own samples in order, so the image is RBDV's.
 *   -DDELAY_LANES=n   lanes that must be waiting before the packet shades (1: RBDV's rule)
 */
#include "lanes.h"

#ifndef DELAY_LANES
#define DELAY_LANES (LANES / 2)
#endif

/* Lanes set in mask m. */
VR_INLINE int count_lanes(vi m)
{
    uvi u;
    u.v = m;
    int n = 0;
    for (int l = 0; l < LANES; ++l) n += u.a[l] != 0;
    return n;
}

__kernel void render(KERNEL_ARGS)
{
    PACKET_PROLOGUE
    vi live = MASK(i < k.n);
    vi held = V0;                   /* lanes holding a visible sample (at their i), not yet shaded */
    Colour hc = no_colour();   /* its colour */
    while (any_lane(live)) {
        vi go = live & ~held;
        PACKET_POINTS               /* a held lane's i has not moved: this is still its sample */
        if (any_lane(go)) {
            sample_or_hold(G, P, lut, x, y, z, go, &acc, &i, &held, &hc, &taken);
            live = MASK(i < k.n);   /* held lanes are still short of their last sample */
        }
        int waiting = count_lanes(held);
        if (waiting >= DELAY_LANES || (waiting && !any_lane(live & ~held))) {
            Weight w = keep_weight(shade_packet(G, P, x, y, z, hc, &k), held);
            shaded += COUNT(held);
            composite_packet(&acc, w, hc, held);
            i = held ? i + 1 : i;
            held = V0;
            live = MASK(i < k.n);
        }
    }
    PACKET_EPILOGUE
}
