/* Shared steps of Volray's ray casters (see docs/model.md for the contract).
 *
 * Every variant file includes this header and differs only in its sample loop,
 * so `diff tvs.cl rbdv.cl` shows exactly the branch distribution.
 *
 * Build options (set by addon/core/opencl/programs.py, recorded in results):
 *   -DVOXEL_T=float|uchar|ushort|short  storage type of the volume on the device
 *   -DVOXEL_FLOAT=0|1                   1: values are already normalised (NaN kept)
 *   -DLUT_SIZE=1024                     entries of the (r, g, b, tau) table
 *   -DTVS_TEST_VALUE=0|1                1: the thesis's literal `sample > 0` test
 */
#ifndef VOLRAY_H
#define VOLRAY_H

#ifndef VOXEL_T
#define VOXEL_T float
#endif
#ifndef VOXEL_FLOAT
#define VOXEL_FLOAT 1
#endif
#ifndef LUT_SIZE
#define LUT_SIZE 1024
#endif
#ifndef TVS_TEST_VALUE
#define TVS_TEST_VALUE 0
#endif

/* Only float4/int4 members: the host mirrors this with a numpy dtype and no
 * member ever needs padding, on any device. */
typedef struct {
    float4 eye;      /* xyz: camera eye (or ortho centre); w: 1 for orthographic */
    float4 forward;  /* unit view direction */
    float4 right;    /* scaled by tan(fov/2) * aspect, or ortho half width */
    float4 up;       /* scaled by tan(fov/2), or ortho half height */
    float4 box_min;  /* world box of the volume (whole voxels) */
    float4 box_max;
    float4 spacing;  /* xyz: voxel size; w: smallest voxel size */
    float4 origin;   /* xyz: centre of voxel (0,0,0); w: step dt in world units */
    float4 shading;  /* ambient, diffuse, specular, shininess */
    float4 misc;     /* x: eps^2 of the gradient fade; y: optical depth stop (ERT);
                        z: value scale, w: value offset (integer storage -> 0..1) */
    int4 dims;       /* nx, ny, nz; w: max samples per ray */
    int4 image;      /* width, height, rect x0, rect y0 */
    int4 rect;       /* rect width, rect height, brick size, unused */
    int4 bricks;     /* bricks along x, y, z; unused */
} Params;

typedef struct {
    float3 colour;   /* premultiplied colour so far */
    float depth;     /* optical depth so far */
    float trans;     /* transmittance exp(-depth) */
} Accum;

/* ------------------------------------------------------------ step 1: ray */

/* Ray through the pixel's centre, in world units; returns the sample count. */
inline int cast_ray(const Params *P, int px, int py, float3 *o, float3 *d, float *t0)
{
    float u = 2.0f * (px + 0.5f) / P->image.x - 1.0f;
    float v = 1.0f - 2.0f * (py + 0.5f) / P->image.y;
    float3 offset = u * P->right.xyz + v * P->up.xyz;
    if (P->eye.w > 0.5f) {
        *o = P->eye.xyz + offset;
        *d = P->forward.xyz;
    } else {
        *o = P->eye.xyz;
        *d = normalize(P->forward.xyz + offset);
    }
    /* Slab test; 1/0 = inf gives the right answer for axis-parallel rays
     * except when the origin lies exactly on a slab plane, where 0*inf = NaN:
     * fmin/fmax then drop the NaN and the other axes decide. */
    float3 inv = 1.0f / *d;
    float3 ta = (P->box_min.xyz - *o) * inv;
    float3 tb = (P->box_max.xyz - *o) * inv;
    float3 tlo = fmin(ta, tb), thi = fmax(ta, tb);
    float tnear = fmax(fmax(tlo.x, tlo.y), fmax(tlo.z, 0.0f));
    float tfar = fmin(thi.x, fmin(thi.y, thi.z));
    *t0 = tnear;
    float dt = P->origin.w;
    if (!(tfar > tnear)) return 0;
    int n = (int)ceil((tfar - tnear) / dt - 0.5f);
    return clamp(n, 0, P->dims.w);
}

/* ------------------------------------------------------- step 2: sampling */

inline float voxel(__global const VOXEL_T *vol, const Params *P, int x, int y, int z)
{
    float raw = (float)vol[(z * P->dims.y + y) * P->dims.x + x];
#if VOXEL_FLOAT
    return raw;
#else
    return clamp(raw * P->misc.z + P->misc.w, 0.0f, 1.0f);
#endif
}

/* Clamp-to-edge trilinear read at index coordinates p (voxel centres at integers). */
inline float sample_volume(__global const VOXEL_T *vol, const Params *P, float3 p)
{
    float3 hi = convert_float3(P->dims.xyz - 1);
    p = clamp(p, (float3)(0.0f), hi);
    float3 f = floor(p);
    float3 w = p - f;
    int3 i = convert_int3(f);
    int3 j = min(i + 1, P->dims.xyz - 1);
    float c00 = mix(voxel(vol, P, i.x, i.y, i.z), voxel(vol, P, j.x, i.y, i.z), w.x);
    float c10 = mix(voxel(vol, P, i.x, j.y, i.z), voxel(vol, P, j.x, j.y, i.z), w.x);
    float c01 = mix(voxel(vol, P, i.x, i.y, j.z), voxel(vol, P, j.x, i.y, j.z), w.x);
    float c11 = mix(voxel(vol, P, i.x, j.y, j.z), voxel(vol, P, j.x, j.y, j.z), w.x);
    return mix(mix(c00, c10, w.y), mix(c01, c11, w.y), w.z);
}

/* Transfer function: (r, g, b, tau) by linear interpolation; NaN -> nothing. */
inline float4 classify(__global const float4 *lut, float s)
{
    if (isnan(s)) return (float4)(0.0f);
    float f = s * (LUT_SIZE - 1);
    int i = min((int)f, LUT_SIZE - 2);
    return mix(lut[i], lut[i + 1], f - (float)i);
}

/* -------------------------------------------------------- step 3: shading */

/* Shading weight of a sample: its premultiplied lit colour and its opacity. */
inline float4 shade(__global const VOXEL_T *vol, const Params *P, float3 p, float4 c, float3 light)
{
    float3 e = P->spacing.xyz;
    float3 g;
    g.x = sample_volume(vol, P, p + (float3)(1, 0, 0)) - sample_volume(vol, P, p - (float3)(1, 0, 0));
    g.y = sample_volume(vol, P, p + (float3)(0, 1, 0)) - sample_volume(vol, P, p - (float3)(0, 1, 0));
    g.z = sample_volume(vol, P, p + (float3)(0, 0, 1)) - sample_volume(vol, P, p - (float3)(0, 0, 1));
    g *= P->spacing.w / (2.0f * e);           /* world-space gradient per smallest voxel */
    if (any(isnan(g))) g = (float3)(0.0f);
    float g2 = dot(g, g);
    float cosine = g2 > 0.0f ? fabs(dot(g, light)) * rsqrt(g2) : 0.0f;
    float4 k = P->shading;
    float3 lit = c.xyz * (k.x + k.y * cosine) + k.z * pow(cosine, k.w);
    float m = g2 / (g2 + P->misc.x);          /* no normal in flat regions: fade lighting in */
    float alpha = -expm1(-c.w);
    return (float4)(alpha * mix(c.xyz, lit, m), alpha);
}

/* ----------------------------------------------------- step 4: compositing */

inline Accum accum_init(void)
{
    Accum a = {(float3)(0.0f), 0.0f, 1.0f};
    return a;
}

/* Front to back: add the weight seen through what is in front, then absorb.
 * Optical depth is summed (not 1 - alpha multiplied) so alphas far below
 * float32's epsilon still add up. */
inline void composite(Accum *a, float4 w, float tau)
{
    a->colour += a->trans * w.xyz;
    a->depth += tau;
    a->trans = exp(-a->depth);
}

/* TVS's test: the sample's classified opacity, or the thesis's raw value. */
#if TVS_TEST_VALUE
#define VISIBLE(s, c) ((s) > 0.0f)
#else
#define VISIBLE(s, c) ((c).w > 0.0f)
#endif

/* -------------------------------------------------------------- plumbing */

/* Index coordinates along the ray: p(t) = o_idx + t * d_idx. */
inline void to_index(const Params *P, float3 o, float3 d, float3 *o_idx, float3 *d_idx)
{
    *o_idx = (o - P->origin.xyz) / P->spacing.xyz;
    *d_idx = d / P->spacing.xyz;
}

/* Brick holding index point p (bricks cover [bB - 1/2, (b+1)B - 1/2)). */
inline int brick_at(const Params *P, float3 p, int3 *b)
{
    float size = (float)P->rect.z;
    int3 q = convert_int3(floor((p + 0.5f) / size));
    *b = clamp(q, (int3)(0), P->bricks.xyz - 1);
    return (b->z * P->bricks.y + b->y) * P->bricks.x + b->x;
}

/* First sample index past brick b, never going backwards. */
inline int skip_brick(const Params *P, int3 b, float3 o_idx, float3 d_idx, float t0, int i)
{
    float size = (float)P->rect.z;
    float3 lo = convert_float3(b) * size - 0.5f;
    float3 hi = lo + size;
    float3 inv = 1.0f / d_idx;
    float3 texit = fmax((lo - o_idx) * inv, (hi - o_idx) * inv);
    float t = fmin(texit.x, fmin(texit.y, texit.z));
    int next = (int)ceil((t - t0) / P->origin.w - 0.5f);
    return max(i + 1, next);
}

inline void write_pixel(const Params *P, __global float4 *out, __global int4 *counters,
                        int gx, int gy, Accum a, int4 count)
{
    int px = P->image.z + gx, py = P->image.w + gy;
    out[py * P->image.x + px] = (float4)(a.colour, -expm1(-a.depth));
    counters[gy * P->rect.x + gx] = count;
}

/* Common prologue of every variant's kernel: one work-item per pixel of the rect. */
#define RAY_PROLOGUE                                                           \
    const Params PP = P_in;                                                    \
    const Params *P = &PP;                                                     \
    int gx = get_global_id(0), gy = get_global_id(1);                          \
    if (gx >= P->rect.x || gy >= P->rect.y) return;                            \
    float3 o, d, o_idx, d_idx;                                                 \
    float t0;                                                                  \
    int n = cast_ray(P, P->image.z + gx, P->image.w + gy, &o, &d, &t0);        \
    to_index(P, o, d, &o_idx, &d_idx);                                         \
    float3 light = -d;                                                         \
    float dt = P->origin.w;                                                    \
    Accum acc = accum_init();                                                  \
    int4 count = (int4)(0);

#define KERNEL_ARGS                                                            \
    __global const VOXEL_T *vol, __global const float4 *lut, const Params P_in, \
    __global const uchar *visible, __global float4 *out, __global int4 *counters

#endif /* VOLRAY_H */
