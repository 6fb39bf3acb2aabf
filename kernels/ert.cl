/* ERT: BVR that stops a ray once its accumulated opacity passes the threshold
 * (misc.y holds the threshold as optical depth, -log1p(-threshold)). */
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
        if (acc.depth > P->misc.y) {
            count.w = i + 1 < n;
            break;
        }
    }
    write_pixel(P, out, counters, gx, gy, acc, count);
}
