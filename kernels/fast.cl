/* FAST: ERT + ESS + RBDV together, the variant users pick: cut rays to the
 * visible bricks' box and jump invisible bricks, skip shading of transparent
 * samples with compositing factored out of the branch, and stop once the ray
 * is opaque enough. */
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
            vi lit = work & MASK(VISIBLE_P(s, c));
            Weight w;
            if (any_lane(lit)) {
                w = keep_weight(shade_packet(G, P, x, y, z, c, &k), lit);
                shaded += COUNT(lit);
            } else {
                w = no_weight();
            }
            composite_packet(&acc, w, c, work);
            i = work ? i + 1 : i;
            vi stop = work & OPAQUE_P(acc, P);
            stopped += COUNT(stop & MASK(i < k.n));
            live = live & ~stop;
        }
        live = live & MASK(i < k.n);
    }
    PACKET_EPILOGUE
}
