/* DELAY on one ray per work-item (the GPU build): iteration delaying with a
 * vote over the work-group, where delay.cl votes over the lanes of a packet.
 * On a GPU a warp runs the shading branch whenever any of its threads wants
 * it, and the others wait masked.  Here a work-item whose sample is visible
 * holds it (it does not advance) while the others keep sampling; the group
 * counts its holders in local memory, and all holders shade together once
 * DELAY_LANES of them wait, or when no work-item can go on without it.  Each
 * work-item still composites its own samples in order, so the image is
 * RBDV's.  Every work-item of the group takes part in every vote (barriers
 * need the whole group), so none returns early: one outside the rect, or with
 * its ray done, votes with nothing to do until the group is done.
 *   -DDELAY_LANES=n   work-items of the group that must be waiting before it shades (1: RBDV's rule)
 */
#define LANES 1
#include "lanes.h"

#ifndef DELAY_LANES
#define DELAY_LANES 32
#endif

__kernel void render(KERNEL_ARGS)
{
    const Params PP = P_in;
    const Params *P = &PP;
    Grid GG = grid_init(vol, index, grad);
    Grid *G = &GG;
    int gx = get_global_id(0), gy = get_global_id(1);
    int inside = gx < P->rect.x && gy < P->rect.y;
    Packet k = cast_packet(P, VR_MIN(gx, P->rect.x - 1), VR_MIN(gy, P->rect.y - 1));
    k.n = inside ? k.n : 0;
    float dt = P->origin.w;
    AccumP acc = accum_packet();
    vi taken = V0, shaded = V0, skipped = V0, stopped = V0;
    vi i = V0;
    __local int votes[2];           /* work-items holding a sample; work-items that can go on without shading */
    int first = get_local_id(0) == 0 && get_local_id(1) == 0;
    vi live = MASK(i < k.n);
    vi held = V0;                   /* holding a visible sample (at i), not yet shaded */
    Colour hc = no_colour();   /* its colour */
    for (;;) {
        if (first) votes[0] = votes[1] = 0;
        barrier(CLK_LOCAL_MEM_FENCE);
        vi go = live & ~held;
        PACKET_POINTS               /* a held work-item's i has not moved: this is still its sample */
        if (any_lane(go)) {
            sample_or_hold(G, P, lut, x, y, z, go, &acc, &i, &held, &hc, &taken);
            live = MASK(i < k.n);   /* a holder is still short of its last sample */
        }
        if (held) atomic_inc(&votes[0]);
        if (live & ~held) atomic_inc(&votes[1]);
        barrier(CLK_LOCAL_MEM_FENCE);
        int waiting = votes[0], going = votes[1];   /* the same for the whole group: the branches below are uniform */
        if (!waiting && !going) break;
        if (waiting >= DELAY_LANES || !going) {
            if (held) {
                /* The ray cast again here, where it shades: Intel's CPU compiler (2026.2) handed
                 * shade_packet a wrong headlight from the k cast before the loop (the image differed
                 * from RBDV's by 0.066 in an eighth of the pixels, alpha and sample counts equal), and a
                 * copy of k did not help; casting is a pure function of the pixel, so kk is k. */
                Packet kk = cast_packet(P, VR_MIN(gx, P->rect.x - 1), VR_MIN(gy, P->rect.y - 1));
                Weight w = keep_weight(shade_packet(G, P, x, y, z, hc, &kk), held);
                shaded += COUNT(held);
                composite_packet(&acc, w, hc, held);
                i = i + 1;
                held = V0;
                live = MASK(i < k.n);
            }
        }
        barrier(CLK_LOCAL_MEM_FENCE);   /* every vote read before the next round resets it */
    }
    if (inside) write_packet(P, out, counters, gx, gy, acc, taken, shaded, skipped, stopped);
}
