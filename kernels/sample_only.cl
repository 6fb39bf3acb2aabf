/* SAMPLE_ONLY: the trilinear limit of the device (make bench, part "limit").
 *
 * The same rays as the variants (cast_ray and to_index of volray.h: same
 * camera, box clipping and sample positions), but each sample is only fetched
 * with the variants' trilinear read: no classification, no shading, no
 * compositing.  Samples per second of this kernel is the best a ray caster
 * that reads every sample can do on the device; each variant's samples per
 * second is reported as a fraction of it.
 *
 * -DLANES=1 (default): one ray per work-item, sample_at() of volray.h.
 * -DLANES=4|8|16: LANES neighbouring rays per work-item in vector registers (-DPACKET_ROWS rows),
 * sample_packet() of lanes.h, as the parallel variants march them.
 *
 * The samples are summed and written out so the compiler cannot drop the
 * reads.  Same arguments as the variants (KERNEL_ARGS), so the host launches
 * it like them; `visible` is unused, and `lut` and `grad` only by the ladder below.
 *
 * -DSTAGE=1|2|3: the stage ladder (bench/limit.py), packets only.  Each rung adds one of the
 * variants' steps to every sample, so the differences between rungs are what each step costs:
 * 1 classifies (the variants' lookup table), 2 also reads the gradient (the variants' read: the
 * gradient volume, or six samples), 3 also lights and composites it, which is BVR's work and
 * BVR's image (the tests compare them).
 */
#ifndef LANES
#define LANES 1
#endif
#ifndef STAGE
#define STAGE 0
#endif

#if LANES == 1 && STAGE == 0
#include "volray.h"

__kernel void sample_only(KERNEL_ARGS)
{
    const Params PP = P_in;
    const Params *P = &PP;
    int gx = get_global_id(0), gy = get_global_id(1);
    if (gx >= P->rect.x || gy >= P->rect.y) return;
    float3 o, d, o_idx, d_idx;
    float t0;
    int n = cast_ray(P, P->image.z + gx, P->image.w + gy, &o, &d, &t0);
    to_index(P, o, d, &o_idx, &d_idx);
    float dt = P->origin.w;
    float sum = 0.0f;
    for (int i = 0; i < n; ++i) {
        float3 p = o_idx + (t0 + (i + 0.5f) * dt) * d_idx;
        sum += sample_volume(vol, P, p);
    }
    Accum acc = accum_init();
    acc.colour.x = sum;
    write_pixel(P, out, counters, gx, gy, acc, (int4)(n, 0, 0, 0));
}

#else
#include "lanes.h"

__kernel void sample_only(KERNEL_ARGS)
{
    PACKET_PROLOGUE
    vf sum = F0;
    vi live = MASK(i < k.n);
    while (any_lane(live)) {
        PACKET_POINTS
        vf s = sample_packet(G, P, x, y, z);
#if STAGE >= 1
        Colour c = classify_packet(lut, P, s);
#endif
#if STAGE == 1
        s = c.r + c.g + c.b + c.tau;
#elif STAGE == 2
        vf gx, gy, gz;
        gradient_packet(G, P, x, y, z, &gx, &gy, &gz);
        s = c.r + c.g + c.b + c.tau + gx + gy + gz;
#elif STAGE == 3
        composite_packet(&acc, shade_packet(G, P, x, y, z, c, &k), c, live);
#endif
        sum = live ? sum + s : sum;
        taken += COUNT(live);
        i = live ? i + 1 : i;
        live = MASK(i < k.n);
    }
#if STAGE < 3
    acc.r = sum;
#endif
    PACKET_EPILOGUE
}
#endif
