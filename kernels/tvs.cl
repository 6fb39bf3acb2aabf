/* TVS: transparent voxel skipping, as the thesis's Figure 9a writes it:
 * a transparent sample skips shading, and each branch composites. */
#include "volray.h"

__kernel void render(KERNEL_ARGS)
{
    RAY_PROLOGUE
    for (int i = 0; i < n; ++i) {
        float3 p = o_idx + (t0 + (i + 0.5f) * dt) * d_idx;
        float s = sample_volume(vol, P, p);
        float4 c = classify(lut, s);
        count.x++;
        float4 w;
        if (VISIBLE(s, c)) {
            w = shade(vol, P, p, c, light);
            count.y++;
            composite(&acc, w, c.w);
        } else {
            w = (float4)(0.0f);
            composite(&acc, w, c.w);
        }
    }
    write_pixel(P, out, counters, gx, gy, acc, count);
}
