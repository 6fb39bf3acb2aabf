/* Shared steps of Volray's ray casters (see docs/model.md for the contract).
 *
 * Every variant file includes lanes.h (packets of rays built on these
 * one-ray steps) and differs only in its sample loop, so
 * `diff tvs.cl rbdv.cl` shows exactly the branch distribution.
 *
 * Build options (set by addon/core/opencl/programs.py, recorded in results):
 *   -DVOXEL_T=float|uchar|ushort|short  storage type of the volume on the device
 *   -DVOXEL_FLOAT=0|1                   1: values are already normalised (NaN kept)
 *   -DVOXEL_WINDOWED=0|1                1: integer values outside the value range (clamp each voxel)
 *   -DLUT_SIZE=1024                     entries of the (r, g, b, tau) table
 *   -DTVS_TEST_VALUE=0|1                1: the thesis's literal `sample > 0` test
 *   -DLANES=1|4|8|16                    rays per work-item (lanes.h)
 *   -DPACKET_ROWS=1|2|4                 rows of pixels a packet covers, LANES / PACKET_ROWS each (lanes.h)
 *   -DLAYOUT_SPARSE=0|1                 0: one dense box (dense.h); 1: brick atlas and index (sparse.h)
 *   -DGRADIENT_VOLUME=0|1               1: shading reads a precomputed gradient volume (dense.h), 0: six reads
 *   -DGRAD_T=uint|short4|float4         element type of that volume: raw integer differences (packed in
 *                                       three 10-bit fields: -DGRAD_PACKED=1; short4: -DGRAD_INT=1), or
 *                                       differences of 0..1 values (float4)
 *   -DGRADIENT_FUSED=0|1                1 (short4 only): each record's w holds the voxel's raw value, so a
 *                                       sample reads the records and its shading reuses them (dense.h)
 *   -DGRADIENT_CELL=0|1                 1: the trilinear interpolant's own gradient, from the sample's corners
 *                                       (dense.h; bench/limit.py only: not the model's gradient)
 *   -DVOXEL_SIGNED=0|1                  1: VOXEL_T is signed (how a fused record's value is unpacked)
 *   -DSHININESS_INT=0|n                 n > 0: the specular power is that integer, taken by squaring (no pow)
 *   -DLUT_SPAN=0|1                      1: a packet outside the table's visible span skips the lookup (lanes.h)
 *   -DSHADING_MATERIAL=0|1              1: the material model (material.h): the material's coefficients from
 *                                       several grids, lights, shadow volumes, the world; 0: the transfer function
 *   -DMATERIAL_CHANNELS=n               the material model's grids per sample (material.h)
 */
/* No fused multiply-adds: a packet and a single ray then round identically,
 * so the 1-lane sequential baseline and the 8-lane parallel build give the
 * same image (contraction alone moved pixels by 1e-4 at cell boundaries). */
#pragma OPENCL FP_CONTRACT OFF

#ifndef VOLRAY_H
#define VOLRAY_H

#ifndef VOXEL_T
#define VOXEL_T float
#endif
#ifndef VOXEL_FLOAT
#define VOXEL_FLOAT 1
#endif
#ifndef VOXEL_WINDOWED
#define VOXEL_WINDOWED 0
#endif
#ifndef LUT_SIZE
#define LUT_SIZE 1024
#endif
#ifndef TVS_TEST_VALUE
#define TVS_TEST_VALUE 0
#endif
#ifndef LAYOUT_SPARSE
#define LAYOUT_SPARSE 0
#endif
#ifndef GRADIENT_VOLUME
#define GRADIENT_VOLUME 0
#endif
#ifndef GRAD_T
#define GRAD_T float4
#endif
#ifndef GRAD_PACKED
#define GRAD_PACKED 0
#endif
#ifndef GRAD_INT
#define GRAD_INT 0
#endif
#ifndef GRADIENT_FUSED
#define GRADIENT_FUSED 0
#endif
#ifndef VOXEL_SIGNED
#define VOXEL_SIGNED 0
#endif
#ifndef GRADIENT_CELL
#define GRADIENT_CELL 0
#endif
#ifndef SHININESS_INT
#define SHININESS_INT 0
#endif
#ifndef LUT_SPAN
#define LUT_SPAN 1
#endif
#ifndef SHADING_MATERIAL
#define SHADING_MATERIAL 0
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
    int4 lead;       /* sparse: grid voxels before the box's first voxel along x, y, z; unused */
    int4 cells;      /* sparse: cells along x, y, z; w: entries of the top table (blocks follow) */
    float4 grad;     /* xyz: gradient-volume units to the shading's gradient per smallest voxel, per axis */
    float4 span;     /* x, y: table positions f = s (LUT_SIZE - 1), [x, y) (+-inf: open), outside which a
                        sample's tau is 0 (classify_packet, LUT_SPAN); zw unused */
    float4 clip_lo;  /* xyz: the box of the visible bricks in index coordinates, which empty space
                        skipping rays start and end in (clip_packet); the whole box when none is cut */
    float4 clip_hi;
} Params;

typedef struct {
    float3 colour;   /* premultiplied colour so far */
    float depth;     /* optical depth so far */
    float trans;     /* transmittance exp(-depth) */
} Accum;

/* PoCL's CPU kernel library marks its builtins (mix, clamp, floor, fmin...)
 * noinline, so every call in the sample loop is a real function call and
 * blocks the work-group vectoriser.  The hot helpers below are written in
 * plain arithmetic and forced inline; only exp/expm1/pow/rsqrt stay calls. */
#define VR_INLINE static inline __attribute__((always_inline))
#define VR_MIN(a, b) ((a) < (b) ? (a) : (b))
#define VR_MAX(a, b) ((a) > (b) ? (a) : (b))
#define VR_CLAMP(x, lo, hi) VR_MIN(VR_MAX((x), (lo)), (hi))
#define VR_LERP(a, b, w) ((a) + ((b) - (a)) * (w))

/* ------------------------------------------------------------ step 1: ray */

/* One axis of the slab test.  A ray parallel to the slab hits it only when
 * its origin lies inside (faces included); 1/0 would give 0*inf = NaN there. */
VR_INLINE int slab(float o, float d, float lo, float hi, float *tnear, float *tfar)
{
    if (d == 0.0f) return o >= lo && o <= hi;
    float inv = 1.0f / d;
    float a = (lo - o) * inv, b = (hi - o) * inv;
    *tnear = VR_MAX(*tnear, VR_MIN(a, b));
    *tfar = VR_MIN(*tfar, VR_MAX(a, b));
    return 1;
}

/* Ray through the pixel's centre, in world units; returns the sample count. */
VR_INLINE int cast_ray(const Params *P, int px, int py, float3 *o, float3 *d, float *t0)
{
    float u = 2.0f * (px + 0.5f) / P->image.x - 1.0f;
    float v = 1.0f - 2.0f * (py + 0.5f) / P->image.y;
    float3 offset = u * P->right.xyz + v * P->up.xyz;
    if (P->eye.w > 0.5f) {
        *o = P->eye.xyz + offset;
        *d = P->forward.xyz;
    } else {
        float3 dir = P->forward.xyz + offset;
        *o = P->eye.xyz;
        *d = dir * rsqrt(dir.x * dir.x + dir.y * dir.y + dir.z * dir.z);
    }
    float tnear = 0.0f, tfar = INFINITY;
    int hit = slab(o->x, d->x, P->box_min.x, P->box_max.x, &tnear, &tfar)
            & slab(o->y, d->y, P->box_min.y, P->box_max.y, &tnear, &tfar)
            & slab(o->z, d->z, P->box_min.z, P->box_max.z, &tnear, &tfar);
    *t0 = tnear;
    if (!hit || !(tfar > tnear)) return 0;
    float steps = (tfar - tnear) / P->origin.w - 0.5f;
    int n = (int)steps;                       /* ceil for positive values */
    n += (float)n < steps;
    return VR_CLAMP(n, 0, P->dims.w);
}

/* ------------------------------------------------------- step 2: sampling */

/* Integer storage maps to 0..1 with misc.z * raw + misc.w.  When the value
 * range covers every stored value (VOXEL_WINDOWED=0) the map is affine with
 * nothing to clamp, so it commutes with interpolation and is applied once per
 * sample (FINISH_UNIT) instead of once per fetched voxel: 8 fetches, 1 map.
 * A window narrower than the data clamps each voxel, as the model says. */
VR_INLINE float to_unit(VOXEL_T raw, const Params *P)
{
#if !VOXEL_FLOAT && VOXEL_WINDOWED
    float v = (float)raw * P->misc.z + P->misc.w;
    return VR_CLAMP(v, 0.0f, 1.0f);
#else
    return (float)raw;
#endif
}

#if VOXEL_FLOAT || VOXEL_WINDOWED
#define FINISH_UNIT(v, P) (v)
#else
#define FINISH_UNIT(v, P) ((v) * (P)->misc.z + (P)->misc.w)
#endif

/* Clamp-to-edge trilinear read at index coordinates (x, y, z), voxel centres
 * at integers.  After clamping the coordinates are >= 0, so truncation is floor;
 * the eight corners share one base index plus per-axis strides (0 at the edge). */
VR_INLINE float sample_at(__global const VOXEL_T *vol, const Params *P, float x, float y, float z)
{
    int nx = P->dims.x, ny = P->dims.y, nz = P->dims.z;
    x = VR_CLAMP(x, 0.0f, (float)(nx - 1));
    y = VR_CLAMP(y, 0.0f, (float)(ny - 1));
    z = VR_CLAMP(z, 0.0f, (float)(nz - 1));
    int ix = (int)x, iy = (int)y, iz = (int)z;
    float wx = x - (float)ix, wy = y - (float)iy, wz = z - (float)iz;
    int sx = ix + 1 < nx ? 1 : 0;
    int sy = iy + 1 < ny ? nx : 0;
    int sz = iz + 1 < nz ? nx * ny : 0;
    __global const VOXEL_T *c = vol + (iz * ny + iy) * nx + ix;
    float c00 = VR_LERP(to_unit(c[0], P), to_unit(c[sx], P), wx);
    float c10 = VR_LERP(to_unit(c[sy], P), to_unit(c[sy + sx], P), wx);
    float c01 = VR_LERP(to_unit(c[sz], P), to_unit(c[sz + sx], P), wx);
    float c11 = VR_LERP(to_unit(c[sz + sy], P), to_unit(c[sz + sy + sx], P), wx);
    return FINISH_UNIT(VR_LERP(VR_LERP(c00, c10, wy), VR_LERP(c01, c11, wy), wz), P);
}

VR_INLINE float sample_volume(__global const VOXEL_T *vol, const Params *P, float3 p)
{
    return sample_at(vol, P, p.x, p.y, p.z);
}

/* Transfer function: (r, g, b, tau) by linear interpolation; NaN -> nothing. */
VR_INLINE float4 classify(__global const float4 *lut, float s)
{
    if (s != s) return (float4)(0.0f);       /* NaN: transparent */
    float f = s * (LUT_SIZE - 1);
    int i = VR_MIN((int)f, LUT_SIZE - 2);
    float w = f - (float)i;
    float4 a = lut[i], b = lut[i + 1];
    return a + (b - a) * w;
}

/* -------------------------------------------------------- step 3: shading */

/* Shading weight of a sample: its premultiplied lit colour and its opacity. */
VR_INLINE float4 shade(__global const VOXEL_T *vol, const Params *P, float3 p, float4 c, float3 light)
{
    float3 g;
    g.x = sample_at(vol, P, p.x + 1.0f, p.y, p.z) - sample_at(vol, P, p.x - 1.0f, p.y, p.z);
    g.y = sample_at(vol, P, p.x, p.y + 1.0f, p.z) - sample_at(vol, P, p.x, p.y - 1.0f, p.z);
    g.z = sample_at(vol, P, p.x, p.y, p.z + 1.0f) - sample_at(vol, P, p.x, p.y, p.z - 1.0f);
    g *= P->spacing.w / (2.0f * P->spacing.xyz);   /* world-space gradient per smallest voxel */
    float g2 = g.x * g.x + g.y * g.y + g.z * g.z;
    if (g2 != g2) { g = (float3)(0.0f); g2 = 0.0f; }  /* a NaN neighbour: no normal */
    float gl = g.x * light.x + g.y * light.y + g.z * light.z;
    float cosine = g2 > 0.0f ? (gl < 0.0f ? -gl : gl) * rsqrt(g2) : 0.0f;
    float4 k = P->shading;
    float3 lit = c.xyz * (k.x + k.y * cosine) + k.z * pow(cosine, k.w);
    float m = g2 / (g2 + P->misc.x);          /* no normal in flat regions: fade lighting in */
    float alpha = -expm1(-c.w);
    return (float4)(alpha * VR_LERP(c.xyz, lit, m), alpha);
}

/* ----------------------------------------------------- step 4: compositing */

VR_INLINE Accum accum_init(void)
{
    Accum a = {(float3)(0.0f), 0.0f, 1.0f};
    return a;
}

/* Front to back: add the weight seen through what is in front, then absorb.
 * Optical depth is summed (not 1 - alpha multiplied) so alphas far below
 * float32's epsilon still add up. */
VR_INLINE void composite(Accum *a, float4 w, float tau)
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
VR_INLINE void to_index(const Params *P, float3 o, float3 d, float3 *o_idx, float3 *d_idx)
{
    *o_idx = (o - P->origin.xyz) / P->spacing.xyz;
    *d_idx = d / P->spacing.xyz;
}

VR_INLINE void write_pixel(const Params *P, __global float4 *out, __global int4 *counters,
                        int gx, int gy, Accum a, int4 count)
{
    int px = P->image.z + gx, py = P->image.w + gy;
    out[py * P->image.x + px] = (float4)(a.colour, -expm1(-a.depth));
    counters[gy * P->rect.x + gx] = count;
}

/* vol: the dense box, or the sparse atlas; index: the sparse index (one unused int when dense);
 * visible: per brick (dense) or per slot (sparse); grad: the gradient volume (one unused element
 * unless GRADIENT_VOLUME). */
#define KERNEL_ARGS                                                            \
    __global const VOXEL_T *vol, __global const int *index,                    \
    __global const float4 *lut, const Params P_in,                             \
    __global const uchar *visible, __global float4 *out, __global int4 *counters, \
    __global const GRAD_T *grad

#endif /* VOLRAY_H */
