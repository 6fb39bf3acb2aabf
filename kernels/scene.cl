/* SCENE: several volumes marched jointly (addon/core/render/scene.py has the model).
 *
 * Every volume takes its own samples along the ray, at its own step, and the samples of all of
 * them are composited front to back in the order of their world distance along the ray (ties:
 * the lower volume first), so volumes whose boxes overlap interleave correctly.  Each volume has
 * its own Params (its local frame's ray basis, box, step, the sparse index, its world scale in
 * forward.w and its index offset in bricks.x), its own 1024-entry table in lut and its slots in
 * the one shared atlas.  The loop is FAST's: early termination on the ray's total optical depth,
 * empty space skipped per volume (its rays cut to the box of its visible bricks, then a brick or a
 * whole uniform cell at a time), transparent samples not shaded.  One ray per work-item
 * (-DLANES=1): the lanes of a packet would each want another volume at every step.  Built with
 * -DLAYOUT_SPARSE=1: every volume is held as bricks.
 */
#include "lanes.h"

#ifndef MAX_VOLUMES
#define MAX_VOLUMES 8
#endif

/* Each volume's table: its 1024 entries of the transfer function's, or the material model's one table,
 * in which each volume finds its own block (material.h). */
#if SHADING_MATERIAL
#define VOLUME_TABLE(lut, v) (lut)
#else
#define VOLUME_TABLE(lut, v) ((lut) + (v) * LUT_SIZE)
#endif

__kernel void render_scene(__global const VOXEL_T *vol, __global const int *index, __global const float4 *lut,
                           __global const Params *volumes, const int count, __global const uchar *visible,
                           __global float4 *out, __global int4 *counters, __global const GRAD_T *shadows)
{
    const Params P0 = volumes[0];  /* image, rect and the stop depth are shared by every volume */
    int gx = get_global_id(0), gy = get_global_id(1);
    if (gx >= P0.rect.x || gy >= P0.rect.y) return;
    Params PV[MAX_VOLUMES];
    Packet K[MAX_VOLUMES];
    Grid G[MAX_VOLUMES];
    int I[MAX_VOLUMES];
    for (int v = 0; v < count; ++v) {
        PV[v] = volumes[v];
        K[v] = cast_packet(&PV[v], gx, gy);
        G[v] = grid_init(vol, index + PV[v].bricks.x, shadows);  /* six-read gradients; the material's shadows */
        I[v] = clip_packet(&PV[v], &K[v]);   /* each volume's ray cut to its visible bricks' box */
    }
    AccumP acc = accum_packet();
    int taken = 0, shaded = 0, skipped = 0, stopped = 0;
    for (;;) {
        int next = -1;
        float nearest = INFINITY;
        for (int v = 0; v < count; ++v) {
            if (I[v] >= K[v].n) continue;
            float tw = (K[v].t0 + ((float)I[v] + 0.5f) * PV[v].origin.w) * PV[v].forward.w;
            if (tw < nearest) { nearest = tw; next = v; }
        }
        if (next < 0) break;
        const Params *P = &PV[next];
        const Packet *k = &K[next];
        Grid *g = &G[next];
        int i = I[next];
        float t = k->t0 + ((float)i + 0.5f) * P->origin.w;
        float x = k->ox + t * k->dx, y = k->oy + t * k->dy, z = k->oz + t * k->dz;
        Region r;
        if (region_packet(g, P, visible, x, y, z, &r) == 0) {
            I[next] = skip_packet(P, k, &r, i, MASK(1));
            skipped += 1;
            continue;
        }
        Sample s = sample_packet(g, P, x, y, z);
        Colour c = classify_packet(VOLUME_TABLE(lut, next), P, s);
        taken += 1;
        Weight w = no_weight();
        if (VISIBLE_P(s, c)) {
            w = shade_packet(g, P, x, y, z, c, k);
            shaded += 1;
        }
        composite_packet(&acc, w, c, MASK(1));
        I[next] = i + 1;
        if (any_lane(OPAQUE_P(acc, &P0))) {
            for (int v = 0; v < count; ++v) stopped |= I[v] < K[v].n;
            break;
        }
    }
    write_packet(&P0, out, counters, gx, gy, acc, taken, shaded, skipped, stopped);
}
