/* FAST: ERT + ESS + RBDV together, the variant users pick: jump invisible
 * bricks, skip shading of transparent samples with compositing factored out
 * of the branch, and stop once the ray is opaque enough. */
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
        float4 w;
        if (VISIBLE(s, c)) {
            w = shade(vol, P, p, c, light);
            count.y++;
        } else {
            w = (float4)(0.0f);
        }
        composite(&acc, w, c.w);
        ++i;
        if (acc.depth > P->misc.y) {
            count.w = i < n;
            break;
        }
    }
    write_pixel(P, out, counters, gx, gy, acc, count);
}
