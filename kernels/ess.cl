/* ESS: BVR that jumps over bricks whose value range is invisible under the
 * transfer function (visible[] is derived on the host from min/max per brick). */
#include "volray.h"

__kernel void render(KERNEL_ARGS)
{
    RAY_PROLOGUE
    int i = 0;
    while (i < n) {
        float3 p = o_idx + (t0 + (i + 0.5f) * dt) * d_idx;
        int3 b;
        if (!visible[brick_at(P, p, &b)]) {
            i = skip_brick(P, b, o_idx, d_idx, t0, i);
            count.z++;
            continue;
        }
        float s = sample_volume(vol, P, p);
        float4 c = classify(lut, s);
        count.x++;
        float4 w = shade(vol, P, p, c, light);
        count.y++;
        composite(&acc, w, c.w);
        ++i;
    }
    write_pixel(P, out, counters, gx, gy, acc, count);
}
