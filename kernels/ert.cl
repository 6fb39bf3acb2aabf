/* ERT: BVR that stops a ray once its accumulated opacity passes the threshold
 * (misc.y holds the threshold as optical depth, -log1p(-threshold)). */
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
        vi stop = live & OPAQUE_P(acc, P);
        stopped += COUNT(stop & MASK(i < k.n));
        live = live & ~stop & MASK(i < k.n);
    }
    PACKET_EPILOGUE
}
