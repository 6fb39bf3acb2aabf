/* SHADOW: the material model's transmittance volumes (docs/model.md, "Shadows and the world").
 *
 * One work-item per point of a coarse grid over the target volume's box (points every `cell` index
 * voxels, corners included): the transmittance, per colour (stored as its optical depth), from the
 * point towards a light through
 * every volume of the scene, each marched in its own frame at its own step, its invisible bricks
 * jumped; or, for the world (kind -1), the mean transmittance out of the scene along the 14 directions
 * of addon/core/render/lighting.py's AMBIENT_DIRECTIONS.  The camera's kernels read these volumes
 * trilinearly, so a light costs one such grid per volume, built once, instead of a march per sample;
 * an orbit of the view reuses them.
 *
 * light: xyz towards a sun (world, unit) or a light's position (world); w: kind (0 sun, 1 point,
 * 2 spot, 3 area; -1 the world; -2 the volumes' glow: the emitted radiance arriving at the point,
 * averaged over the same 14 directions, stored as it is; -3 both from the same marches, the glow in
 * the record after the occlusion's).  out: the point's record at offset + stride times its index
 * (stride 2 for -3).  frames: per volume its world-to-local rows, then local-to-world's.
 */
#define LANES 1
#include "lanes.h"

#ifndef MAX_VOLUMES
#define MAX_VOLUMES 8
#endif
#ifndef MATERIAL_EXTINCTION
#define MATERIAL_EXTINCTION(id, k, s, o) MATERIAL_EVAL(id, k, s, o)
#endif

__constant float AMBIENT[14][3] = {
    {1.0f, 0.0f, 0.0f}, {-1.0f, 0.0f, 0.0f}, {0.0f, 1.0f, 0.0f}, {0.0f, -1.0f, 0.0f}, {0.0f, 0.0f, 1.0f},
    {0.0f, 0.0f, -1.0f},
    {-0.5773502691896258f, -0.5773502691896258f, -0.5773502691896258f},
    {-0.5773502691896258f, -0.5773502691896258f, 0.5773502691896258f},
    {-0.5773502691896258f, 0.5773502691896258f, -0.5773502691896258f},
    {-0.5773502691896258f, 0.5773502691896258f, 0.5773502691896258f},
    {0.5773502691896258f, -0.5773502691896258f, -0.5773502691896258f},
    {0.5773502691896258f, -0.5773502691896258f, 0.5773502691896258f},
    {0.5773502691896258f, 0.5773502691896258f, -0.5773502691896258f},
    {0.5773502691896258f, 0.5773502691896258f, 0.5773502691896258f}};

VR_INLINE float3 affine(__global const float4 *rows, float3 p)
{
    return (float3)(dot(rows[0].xyz, p) + rows[0].w, dot(rows[1].xyz, p) + rows[1].w, dot(rows[2].xyz, p) + rows[2].w);
}

VR_INLINE float3 linear3(__global const float4 *rows, float3 d)
{
    return (float3)(dot(rows[0].xyz, d), dot(rows[1].xyz, d), dot(rows[2].xyz, d));
}

/* One ray from o in direction d (local, unit) as a packet of one lane, in index coordinates: what
 * region_packet and skip_packet jump invisible bricks with. */
VR_INLINE Packet ray_packet(const Params *P, float3 o, float3 d, float tnear, int n)
{
    Packet k;
    k.ox = (o.x - P->origin.x) / P->spacing.x; k.oy = (o.y - P->origin.y) / P->spacing.y;
    k.oz = (o.z - P->origin.z) / P->spacing.z;
    k.dx = d.x / P->spacing.x; k.dy = d.y / P->spacing.y; k.dz = d.z / P->spacing.z;
    k.ix = 1.0f / k.dx; k.iy = 1.0f / k.dy; k.iz = 1.0f / k.dz;
    k.lx = -d.x; k.ly = -d.y; k.lz = -d.z;
    k.t0 = tnear; k.n = n;
    return k;
}

/* The optical depth, per colour, of one volume along a world ray from pw in direction dw (unit) for at
 * most `far` world units: the camera kernels' samples (t0 + (i + 1/2) dt), the last segment cut at the
 * end, invisible bricks jumped as empty space skipping jumps them. */
VR_INLINE float3 march(Grid *G, const Params *P, __global const float4 *lut, __global const uchar *visible,
                       __global const float4 *w2l, float3 pw, float3 dw, float far)
{
    float3 o = affine(w2l, pw);
    float3 d = linear3(w2l, dw);
    float len = length(d);                 /* local units per world unit */
    d /= len;
    float tnear = 0.0f, tfar = INFINITY;
    int hit = slab(o.x, d.x, P->box_min.x, P->box_max.x, &tnear, &tfar)
            & slab(o.y, d.y, P->box_min.y, P->box_max.y, &tnear, &tfar)
            & slab(o.z, d.z, P->box_min.z, P->box_max.z, &tnear, &tfar);
    tfar = fmin(tfar, far * len);
    float3 depth = (float3)(0.0f);
    if (!hit || !(tfar > tnear)) return depth;
    float dt = P->origin.w;
    int n = (int)ceil((tfar - tnear) / dt);
    n = VR_MIN(n, P->dims.w);
    Packet k = ray_packet(P, o, d, tnear, n);
    __global const float4 *M = lut + P->lead.w;
    float f = M[2].x;
    int id = m_int(M[0], 3);
    for (int i = 0; i < n;) {
        float t = tnear + ((float)i + 0.5f) * dt;
        float x = k.ox + t * k.dx, y = k.oy + t * k.dy, z = k.oz + t * k.dz;
        Region r;
        if (region_packet(G, P, visible, x, y, z, &r) == 0) {
            i = skip_packet(P, &k, &r, i, MASK(1));
            continue;
        }
        Sample s = sample_packet(G, P, x, y, z);
        Coef c = {F0, F0, F0, F0, F0, F0, F0, F0, F0};
        MATERIAL_EXTINCTION(id, m_numbers(M), &s, &c);
        float seg = fmin(dt, tfar - (tnear + (float)i * dt));
        depth += (float3)(m_finite(c.sr + c.ar), m_finite(c.sg + c.ag), m_finite(c.sb + c.ab)) * (f * seg);
        i += 1;
    }
    return depth;
}

/* The emitted radiance, per colour, reaching pw from direction dw through one volume: the camera's
 * compositing of emission and extinction, without scattering (one scattering of emission is what the
 * camera's shading adds with it); invisible bricks (neither emission nor extinction) jumped.  *through
 * gets the optical depth of the way (march's, from the same samples: the world's occlusion). */
VR_INLINE float3 glow(Grid *G, const Params *P, __global const float4 *lut, __global const uchar *visible,
                      __global const float4 *w2l, float3 pw, float3 dw, float3 *through)
{
    float3 o = affine(w2l, pw);
    float3 d = linear3(w2l, dw);
    d /= length(d);
    float tnear = 0.0f, tfar = INFINITY;
    int hit = slab(o.x, d.x, P->box_min.x, P->box_max.x, &tnear, &tfar)
            & slab(o.y, d.y, P->box_min.y, P->box_max.y, &tnear, &tfar)
            & slab(o.z, d.z, P->box_min.z, P->box_max.z, &tnear, &tfar);
    float3 light = (float3)(0.0f), depth = (float3)(0.0f);
    *through = depth;
    if (!hit || !(tfar > tnear)) return light;
    float dt = P->origin.w;
    int n = VR_MIN((int)ceil((tfar - tnear) / dt), P->dims.w);
    __global const float4 *M = lut + P->lead.w;
    float f = M[2].x;
    int id = m_int(M[0], 3);
    Packet k = ray_packet(P, o, d, tnear, n);
    for (int i = 0; i < n; ++i) {
        float t = tnear + ((float)i + 0.5f) * dt;
        float x = k.ox + t * k.dx, y = k.oy + t * k.dy, z = k.oz + t * k.dz;
        Region r;
        if (region_packet(G, P, visible, x, y, z, &r) == 0) {   /* no emission, no extinction: jumped */
            i = skip_packet(P, &k, &r, i, MASK(1)) - 1;
            continue;
        }
        Sample s = sample_packet(G, P, x, y, z);
        Coef c = {F0, F0, F0, F0, F0, F0, F0, F0, F0};
        MATERIAL_EVAL(id, m_numbers(M), &s, &c);
        float seg = fmin(dt, tfar - (tnear + (float)i * dt));
        float3 sigma = (float3)(m_finite(c.sr + c.ar), m_finite(c.sg + c.ag), m_finite(c.sb + c.ab)) * f;
        float3 e = (float3)(m_finite(c.er), m_finite(c.eg), m_finite(c.eb)) * f;
        float3 tau = sigma * seg;
        float3 w = (float3)(m_segment(tau.x, seg), m_segment(tau.y, seg), m_segment(tau.z, seg));
        light += exp(-depth) * e * w;
        depth += tau;
    }
    *through = depth;
    return light;
}

__kernel void shadow(__global const VOXEL_T *vol, __global const int *index, __global const float4 *lut,
                     __global const Params *volumes, const int count, __global const uchar *visible,
                     __global const float4 *frames, const int target, const float4 light, const int4 points,
                     const float4 cell, __global float4 *out, const int offset,
                     const int stride)
{
    int i = get_global_id(0), j = get_global_id(1), kz = get_global_id(2);
    if (i >= points.x || j >= points.y || kz >= points.z) return;
    Params PV[MAX_VOLUMES];
    Grid G[MAX_VOLUMES];
    for (int v = 0; v < count; ++v) {
        PV[v] = volumes[v];
        G[v] = grid_init(vol, index + PV[v].bricks.x, (__global const GRAD_T *)0);
    }
    const Params *T = &PV[target];
    /* the grid point in the target's index coordinates, then in the world */
    float3 q = (float3)((float)i * cell.x, (float)j * cell.y, (float)kz * cell.z);
    q = fmin(q, (float3)((float)(T->dims.x - 1), (float)(T->dims.y - 1), (float)(T->dims.z - 1)));
    float3 here = T->origin.xyz + q * T->spacing.xyz;
    float3 pw = affine(frames + 6 * target + 3, here);
    float3 trans = (float3)(0.0f);
    int kind = (int)light.w;
    int ways = kind < 0 ? 14 : 1;
    int at = offset + stride * ((kz * points.y + j) * points.x + i);
    if (kind <= -2) {   /* the glow: stored as radiance, the mean over the directions; -3: and the occlusion */
        float3 sum = (float3)(0.0f), seen = (float3)(0.0f);
        for (int a = 0; a < 14; ++a) {
            float3 dw = (float3)(AMBIENT[a][0], AMBIENT[a][1], AMBIENT[a][2]);
            float3 depth = (float3)(0.0f), part;
            for (int v = 0; v < count; ++v) {
                sum += glow(&G[v], &PV[v], lut, visible, frames + 6 * v, pw, dw, &part);
                depth += part;
            }
            seen += exp(-depth);
        }
        if (kind == -3) {
            out[at] = (float4)(-log(fmax(seen / 14.0f, (float3)(1e-30f))), 0.0f);
            at += 1;
        }
        out[at] = (float4)(sum / 14.0f, 0.0f);
        return;
    }
    for (int a = 0; a < ways; ++a) {
        float3 dw;
        float far = INFINITY;
        if (kind < 0) {
            dw = (float3)(AMBIENT[a][0], AMBIENT[a][1], AMBIENT[a][2]);
        } else if (kind == 0) {
            dw = light.xyz;
        } else {
            float3 off = light.xyz - pw;
            far = length(off);
            dw = far > 0.0f ? off / far : (float3)(0.0f, 0.0f, 1.0f);
        }
        float3 depth = (float3)(0.0f);
        for (int v = 0; v < count; ++v)
            depth += march(&G[v], &PV[v], lut, visible, frames + 6 * v, pw, dw, far);
        trans += exp(-depth);
    }
    trans /= (float)ways;
    /* stored as optical depth: it varies nearly linearly between the points where the transmittance is
     * exponential, so the camera's trilinear reads of it err far less (exp is applied after the read) */
    float3 depth = -log(fmax(trans, (float3)(1e-30f)));
    out[at] = (float4)(depth, 0.0f);
}
