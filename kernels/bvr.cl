/* BVR: basic volume rendering. Every sample inside the box is sampled,
 * classified, shaded and composited; nothing is skipped. */
#include "volray.h"

__kernel void render(KERNEL_ARGS)
{
    RAY_PROLOGUE
    for (int i = 0; i < n; ++i) {
        float3 p = o_idx + (t0 + (i + 0.5f) * dt) * d_idx;
        float s = sample_volume(vol, P, p);
        float4 c = classify(lut, s);
        count.x++;
        float4 w = shade(vol, P, p, c, light);
        count.y++;
        composite(&acc, w, c.w);
    }
    write_pixel(P, out, counters, gx, gy, acc, count);
}
