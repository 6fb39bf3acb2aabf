/* Packets of LANES rays per work-item: the CPU's vector lanes used as a GPU uses its warps.
 *
 * PoCL does not vectorise these kernels across work-items (the per-ray sample
 * loop has a data-dependent trip count, and its builtins are out-of-line
 * calls), so each work-item marches LANES neighbouring pixels together in
 * floatLANES registers (over PACKET_ROWS rows, below).  A lane whose ray is
 * done, or whose branch is not taken, is masked, exactly like a diverged GPU
 * thread: the packet pays for both sides of a divergent branch.  -DLANES=1
 * builds the same source for one ray per work-item, the sequential baseline.
 *
 * Masks are the results of comparisons (vectors: -1 true; scalars: 1) and are
 * only ever used as the condition of ?:, so both widths behave alike.
 */
#ifndef LANES_H
#define LANES_H

#include "volray.h"

#ifndef LANES
#define LANES 8
#endif

#if LANES == 1
typedef float vf;
typedef int vi;
#define TO_VI(x) ((int)(x))
#define TO_VF(x) ((float)(x))
#elif LANES == 4
typedef float4 vf;
typedef int4 vi;
#define TO_VI(x) __builtin_convertvector((x), int4)
#define TO_VF(x) __builtin_convertvector((x), float4)
#elif LANES == 8
typedef float8 vf;
typedef int8 vi;
#define TO_VI(x) __builtin_convertvector((x), int8)
#define TO_VF(x) __builtin_convertvector((x), float8)
#elif LANES == 16
/* One AVX-512 register of floats.  On a Xeon with AVX-512, Intel's CPU runtime ran BVR, RBDV,
 * FAST and AUTO x1.03 to x1.27 faster at 16 (4 x 4 pixels) than at 8 (2 x 4), DELAY x0.90 to x1.04;
 * PoCL ran FAST x0.70 as fast there, and once crashed at 16 on an AVX2 EPYC.  So 16 is used only
 * where bench/drivers.py measured it faster, after rendering it in a child process. */
typedef float16 vf;
typedef int16 vi;
#define TO_VI(x) __builtin_convertvector((x), int16)
#define TO_VF(x) __builtin_convertvector((x), float16)
#else
#error "LANES must be 1, 4, 8 or 16"
#endif

/* A packet's pixels: PACKET_COLS x PACKET_ROWS of the rect, lane l at column l % PACKET_COLS and
 * row l / PACKET_COLS.  Two rows (4 x 2 at 8 lanes) keep a packet's rays closer together than one
 * row of eight, so their lengths and skip decisions differ less and fewer lanes idle. */
#ifndef PACKET_ROWS
#define PACKET_ROWS 1
#endif
#if LANES % PACKET_ROWS != 0
#error "PACKET_ROWS must divide LANES"
#endif
#define PACKET_COLS (LANES / PACKET_ROWS)
#define LANE_X(l) ((l) % PACKET_COLS)
#define LANE_Y(l) ((l) / PACKET_COLS)

/* Lane-wise access through unions: plain loads and stores that the compiler
 * keeps in registers, no vload/vstore calls. */
typedef union { vf v; float a[LANES]; } uvf;
typedef union { vi v; int a[LANES]; } uvi;

/* A vector of type T from the lanes' scalars f(0) .. f(LANES - 1), as a vector literal, which the
 * compilers build in registers.  Writing a union's lanes and reading it back as one vector goes
 * through the stack instead, where the wide load waits for the narrow stores to retire (no store
 * forwarding).  Every gather builds its vectors this way: PoCL's bare trilinear read of the engine
 * and abdomen CTs went from 182-199 to 329-361 M samples/s (AMD EPYC, AVX2, 8 lanes, alternated);
 * classify_packet went 5% faster.  Reading lanes out of a union (a wide store, narrow loads) is
 * forwarded, and stays. */
#if LANES == 16
#define LANE_VECTOR(T, f) ((T)(f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7), \
                           f(8), f(9), f(10), f(11), f(12), f(13), f(14), f(15)))
#elif LANES == 8
#define LANE_VECTOR(T, f) ((T)(f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7)))
#elif LANES == 4
#define LANE_VECTOR(T, f) ((T)(f(0), f(1), f(2), f(3)))
#else
#define LANE_VECTOR(T, f) ((T)(f(0)))
#endif

/* Masks are -1 (true) or 0 in every lane, so &, | and ~ combine them and
 * ?: reads them, at any width (a scalar comparison gives 1: negate it). */
#if LANES == 1
#define MASK(c) (-(c))
#else
#define MASK(c) (c)
#endif

#define V1 ((vi)(1))
#define V0 ((vi)(0))
#define F0 ((vf)(0.0f))
#define COUNT(m) ((m) ? V1 : V0)

VR_INLINE int any_lane(vi m)
{
    uvi u;
    u.v = m;
    int r = 0;
    for (int l = 0; l < LANES; ++l) r |= u.a[l];
    return r != 0;
}

VR_INLINE vf vmin(vf a, vf b) { return a < b ? a : b; }
VR_INLINE vf vmax(vf a, vf b) { return a > b ? a : b; }

/* One axis of the slab test on every lane (see slab): a lane whose ray is parallel to the slab
 * keeps its interval and misses unless its origin lies inside (faces included). */
VR_INLINE vi slab_packet(vf o, vf d, float lo, float hi, vf *tnear, vf *tfar)
{
    vi flat = MASK(d == 0.0f);
    vf inv = 1.0f / (flat ? (vf)(1.0f) : d);
    vf a = (lo - o) * inv, b = (hi - o) * inv;
    *tnear = flat ? *tnear : vmax(*tnear, vmin(a, b));
    *tfar = flat ? *tfar : vmin(*tfar, vmax(a, b));
    return flat ? MASK(o >= lo) & MASK(o <= hi) : (vi)(-1);
}

/* One ray per lane, as the scalar cast_ray defines it, on whole vectors: the same operations in
 * the same order, so every lane gets cast_ray's ray (a per-lane call cost 9% to 11% of FAST's time:
 * a dozen scalar divisions a ray).  The rest of the packet is padded with empty rays so the last
 * packet of a row needs no special case. */
typedef struct {
    vf ox, oy, oz, dx, dy, dz;  /* index coordinates: p(t) = o + t d */
    vf ix, iy, iz;              /* 1 / d (empty space skipping's exits; unused where d is 0) */
    vf lx, ly, lz;              /* headlight (towards the eye), world space */
    vf t0;
    vi n;
} Packet;

VR_INLINE Packet cast_packet(const Params *P, int gx, int gy)
{
#define CP_X(l) (float)(P->image.z + VR_MIN(gx + LANE_X(l), P->rect.x - 1))
#define CP_Y(l) (float)(P->image.w + VR_MIN(gy + LANE_Y(l), P->rect.y - 1))
#define CP_IN(l) (gx + LANE_X(l) < P->rect.x && gy + LANE_Y(l) < P->rect.y ? -1 : 0)
    vf px = LANE_VECTOR(vf, CP_X), py = LANE_VECTOR(vf, CP_Y);
    vi inside = LANE_VECTOR(vi, CP_IN);
#undef CP_X
#undef CP_Y
#undef CP_IN
    vf u = 2.0f * (px + 0.5f) / (float)P->image.x - 1.0f;
    vf v = 1.0f - 2.0f * (py + 0.5f) / (float)P->image.y;
    vf offx = u * P->right.x + v * P->up.x;
    vf offy = u * P->right.y + v * P->up.y;
    vf offz = u * P->right.z + v * P->up.z;
    vf ox, oy, oz, dx, dy, dz;
    if (P->eye.w > 0.5f) {
        ox = P->eye.x + offx; oy = P->eye.y + offy; oz = P->eye.z + offz;
        dx = (vf)(P->forward.x); dy = (vf)(P->forward.y); dz = (vf)(P->forward.z);
    } else {
        vf fx = P->forward.x + offx, fy = P->forward.y + offy, fz = P->forward.z + offz;
        vf r = rsqrt(fx * fx + fy * fy + fz * fz);
        ox = (vf)(P->eye.x); oy = (vf)(P->eye.y); oz = (vf)(P->eye.z);
        dx = fx * r; dy = fy * r; dz = fz * r;
    }
    vf tnear = F0, tfar = (vf)(INFINITY);
    vi hit = slab_packet(ox, dx, P->box_min.x, P->box_max.x, &tnear, &tfar)
           & slab_packet(oy, dy, P->box_min.y, P->box_max.y, &tnear, &tfar)
           & slab_packet(oz, dz, P->box_min.z, P->box_max.z, &tnear, &tfar);
    hit &= MASK(tfar > tnear);
    vf steps = (tfar - tnear) / P->origin.w - 0.5f;
    steps = hit ? steps : F0;                  /* a miss may be inf or NaN: never converted */
    steps = vmin(steps, (vf)((float)P->dims.w));
    vi n = TO_VI(steps);                       /* ceil for positive values */
    n = TO_VF(n) < steps ? n + 1 : n;
    n = n < 0 ? V0 : (n > P->dims.w ? (vi)(P->dims.w) : n);
    vf oix = (ox - P->origin.x) / P->spacing.x, oiy = (oy - P->origin.y) / P->spacing.y;
    vf oiz = (oz - P->origin.z) / P->spacing.z;
    vf dix = dx / P->spacing.x, diy = dy / P->spacing.y, diz = dz / P->spacing.z;
    Packet k = {oix, oiy, oiz, dix, diy, diz, 1.0f / dix, 1.0f / diy, 1.0f / diz, -dx, -dy, -dz, tnear,
                inside & hit ? n : V0};
    return k;
}

/* The region empty space skipping tests for each lane: lower corner and edge in index coordinates. */
typedef struct { vf x, y, z, size; } Region;

/* Lane-wise gather of stored values (box voxels or slot values), mapped to 0..1: what both layouts
 * read their trilinear corners with. */
VR_INLINE vf gather(__global const VOXEL_T *vol, const Params *P, vi index)
{
    uvi i;
    i.v = index;
#define GATHER_LANE(l) to_unit(vol[i.a[l]], P)
    return LANE_VECTOR(vf, GATHER_LANE);
#undef GATHER_LANE
}

/* The cell of a clamp-to-edge trilinear read: the index of its lower corner, the strides to the
 * other corners and the weights.  point_cell fills it for a grid of nx x ny x nz points (x fastest;
 * a stride is 0 at the last point): the dense box's voxels and the material model's lighting volumes;
 * sparse.h's slot_cell for a slot of the atlas. */
typedef struct { vi b, sx, sy, sz; vf wx, wy, wz; } Cell;

/* The clamp to the points' box and the weights of every cell reader: the lower corner's point
 * indices in *ix, *iy, *iz, the weights in the cell (its index and strides are the reader's). */
VR_INLINE Cell clamped_cell(int nx, int ny, int nz, vf x, vf y, vf z, vi *ix, vi *iy, vi *iz)
{
    x = vmin(vmax(x, F0), (vf)(nx - 1));
    y = vmin(vmax(y, F0), (vf)(ny - 1));
    z = vmin(vmax(z, F0), (vf)(nz - 1));
    *ix = TO_VI(x); *iy = TO_VI(y); *iz = TO_VI(z);
    Cell c;
    c.wx = x - TO_VF(*ix); c.wy = y - TO_VF(*iy); c.wz = z - TO_VF(*iz);
    return c;
}

VR_INLINE Cell point_cell(int nx, int ny, int nz, vf x, vf y, vf z)
{
    vi ix, iy, iz;
    Cell c = clamped_cell(nx, ny, nz, x, y, z, &ix, &iy, &iz);
    c.sx = ix + 1 < nx ? V1 : V0;
    c.sy = iy + 1 < ny ? (vi)(nx) : V0;
    c.sz = iz + 1 < nz ? (vi)(nx * ny) : V0;
    c.b = (iz * ny + iy) * nx + ix;
    return c;
}

/* Trilinear blend of eight corner values (x first, then y, then z: sample_at's order). */
VR_INLINE vf trilerp(vf c000, vf c100, vf c010, vf c110, vf c001, vf c101, vf c011, vf c111, const Cell *q)
{
    vf c00 = c000 + (c100 - c000) * q->wx, c10 = c010 + (c110 - c010) * q->wx;
    vf c01 = c001 + (c101 - c001) * q->wx, c11 = c011 + (c111 - c011) * q->wx;
    vf c0 = c00 + (c10 - c00) * q->wy, c1 = c01 + (c11 - c01) * q->wy;
    return c0 + (c1 - c0) * q->wz;
}

/* Where the voxels are: the dense box or the sparse atlas.  Each header defines
 * Grid, sample_packet (the trilinear read) and region_packet (the region a point
 * lies in for empty space skipping, and whether it is visible). */
#if LAYOUT_SPARSE
#include "sparse.h"
#else
#include "dense.h"
#endif

/* Exit distance of one axis of each lane's region [lo, lo + size) (inf when the ray is parallel to
 * it), with the packet's inverse direction instead of a division: a few ulps, far inside the margin
 * skip_packet gives back. */
VR_INLINE vf region_exit_packet(vf o, vf d, vf inv, vf lo, vf size)
{
    vf face = d > 0.0f ? lo + size : lo;
    return d == 0.0f ? (vf)(INFINITY) : (face - o) * inv;
}

/* Next sample index of every lane in mask m past its region, on whole vectors (the jump of empty
 * space skipping costs a handful of vector operations, not a division per lane): the first sample
 * past the cube of index space, never going backwards (a sample inside the region is past it only
 * once the ray has left it).  A thousandth of a step, and a millionth of the exit's distance from the
 * eye (positions round with it), are given back, so float rounding at the face can only add a
 * sample, never skip one. */
VR_INLINE vi skip_packet(const Params *P, const Packet *k, const Region *r, vi i, vi m)
{
    vf tx = region_exit_packet(k->ox, k->dx, k->ix, r->x, r->size);
    vf ty = region_exit_packet(k->oy, k->dy, k->iy, r->y, r->size);
    vf tz = region_exit_packet(k->oz, k->dz, k->iz, r->z, r->size);
    vf t = vmin(tx, vmin(ty, tz));
    /* t and the sample positions round with the eye's distance, not the box's size: beyond the
     * thousandth of a step, give back a few ulps of t (in steps) so a far camera never loses a sample. */
    vf margin = 1e-3f + 1e-6f * (t + k->t0) / P->origin.w;
    vf steps = (t - k->t0) / P->origin.w - 0.5f - margin;
    steps = vmin(steps, (vf)((float)P->dims.w));   /* past the last sample anyway; keeps the int exact */
    vi next = TO_VI(steps);
    next = TO_VF(next) < steps ? next + 1 : next;  /* ceil; negative values never exceed i + 1 */
    next = next > i + 1 ? next : i + 1;
    next = steps == steps ? next : i + 1;         /* a NaN exit (0 * inf at a denormal direction): one step */
    return m ? next : i;
}

/* Empty space skipping's first and last jumps, made before the loop: each lane's samples are cut
 * to those inside the box of the visible bricks (P->clip_lo, clip_hi: index coordinates, from the
 * host's visibility table).  Every sample outside that box lies in an invisible brick, which the
 * loop would only have jumped, so the same samples are taken at the same positions (the ray keeps
 * the volume box's t0) and the image does not change; what is saved is the walk through the empty
 * margin around the visible part, a region test and a jump per brick or macrocell it crosses.  As
 * in skip_packet, a thousandth of a step and a millionth of the distance are given back at both
 * ends, so float rounding can only keep a sample, never cut one.  Returns each lane's first sample
 * index; k->n becomes one past its last (0 for a ray that misses the box). */
VR_INLINE vi clip_packet(const Params *P, Packet *k)
{
    vf tnear = F0, tfar = (vf)(INFINITY);
    vi hit = slab_packet(k->ox, k->dx, P->clip_lo.x, P->clip_hi.x, &tnear, &tfar)
           & slab_packet(k->oy, k->dy, P->clip_lo.y, P->clip_hi.y, &tnear, &tfar)
           & slab_packet(k->oz, k->dz, P->clip_lo.z, P->clip_hi.z, &tnear, &tfar);
    vi nan = MASK(tnear != tnear) | MASK(tfar != tfar);
    hit &= MASK(tfar >= tnear);
    float dt = P->origin.w, most = (float)P->dims.w;
    vf margin = 1e-3f + 1e-6f * (tfar + k->t0) / dt;
    /* sample i sits at t0 + (i + 1/2) dt: it is inside when a <= i <= b */
    vf a = vmin(vmax((tnear - k->t0) / dt - 0.5f - margin, (vf)(-1.0f)), (vf)(most));
    vf b = vmin(vmax((tfar - k->t0) / dt - 0.5f + margin, (vf)(-1.0f)), (vf)(most));
    vi first = TO_VI(a);
    first = TO_VF(first) < a ? first + 1 : first;   /* ceil (truncation is ceil below zero) */
    vi last = TO_VI(b);
    last = TO_VF(last) > b ? last - 1 : last;       /* floor (truncation is floor above zero) */
    first = first < 0 ? V0 : first;
    vi end = last + 1 > k->n ? k->n : last + 1;
    end = end < first ? first : end;
    end = nan ? k->n : (hit ? end : V0);            /* a NaN bound (a denormal direction): no cut */
    first = nan ? V0 : (hit ? (first > end ? end : first) : V0);
    k->n = end;
    return first;
}

#if SHADING_MATERIAL
/* The material model's sample, classification, shading and compositing (docs/model.md, "The material
 * model"): the same names, so every variant's loop runs under either model unchanged. */
#include "material.h"
#else
/* A sample of the transfer-function model: the volume's one value per lane. */
typedef vf Sample;

/* A classified packet: colour and optical depth per lane (zero for NaN). */
typedef struct { vf r, g, b, tau; } Colour;

VR_INLINE Colour no_colour(void)
{
    Colour c = {F0, F0, F0, F0};
    return c;
}

/* Every lane's (r, g, b, tau) from the table (see classify).  With LUT_SPAN, a packet none of whose
 * lanes lies inside the table's visible span (P->span: table positions [x, y), outside which both
 * entries a sample reads have tau = 0, addon/core/look/transfer.py's visible_span) is transparent without
 * the table: two comparisons instead of a lookup per lane, on the samples of air and hidden tissue
 * that are most of a CT's.  The image is unchanged (a sample with tau = 0 weighs nothing, whatever
 * its colour).  Measured against every sample looked up (AMD EPYC, 5 volumes, 8 variants, alternated):
 * x1.14 in geometric mean on Intel's driver, TVS and RBDV x1.09 to x1.54; x1.09 on PoCL.  Testing the
 * span lane by lane inside a straddling packet bought nothing more (x1.01). */
VR_INLINE Colour classify_packet(__global const float4 *lut, const Params *P, vf s)
{
#if LUT_SPAN
    vf f = s * (float)(LUT_SIZE - 1);   /* classify's own product: the same rounding */
    if (!any_lane(MASK(f >= P->span.x) & MASK(f < P->span.y))) {
        Colour none = {F0, F0, F0, F0};
        return none;
    }
#endif
    uvf u;
    u.v = s;
    float4 q[LANES];   /* each lane's (r, g, b, tau), then regrouped per channel in registers */
    for (int l = 0; l < LANES; ++l) q[l] = classify(lut, u.a[l]);
#define Q_R(l) q[l].x
#define Q_G(l) q[l].y
#define Q_B(l) q[l].z
#define Q_T(l) q[l].w
    Colour c = {LANE_VECTOR(vf, Q_R), LANE_VECTOR(vf, Q_G), LANE_VECTOR(vf, Q_B), LANE_VECTOR(vf, Q_T)};
#undef Q_R
#undef Q_G
#undef Q_B
#undef Q_T
    return c;
}

/* Shading weight (premultiplied lit colour, opacity) of every lane (see shade). */
typedef struct { vf r, g, b, a; } Weight;

/* The specular term's power: by squaring when the host found an integer exponent (the default
 * 32 is five squarings), which costs a few multiplies where PoCL's pow is an out-of-line call. */
VR_INLINE vf shine(vf c, float shininess)
{
#if SHININESS_INT > 0
    vf r = (vf)(1.0f), b = c;
    for (int e = SHININESS_INT; e; e >>= 1) {   /* a constant trip count: unrolled */
        if (e & 1) r *= b;
        b *= b;
    }
    return r;
#else
    return pow(c, (vf)(shininess));
#endif
}

VR_INLINE Weight shade_packet(Grid *G, const Params *P, vf x, vf y, vf z, Colour c, const Packet *k)
{
    vf gx, gy, gz;
    gradient_packet(G, P, x, y, z, &gx, &gy, &gz);   /* per smallest voxel (dense.h, sparse.h) */
    vf g2 = gx * gx + gy * gy + gz * gz;
    vi bad = g2 != g2;                         /* a NaN neighbour: no normal */
    g2 = bad ? F0 : g2;
    vf gl = bad ? F0 : gx * k->lx + gy * k->ly + gz * k->lz;
    vf cosine = g2 > 0.0f ? (gl < 0.0f ? -gl : gl) / sqrt(g2 > 0.0f ? g2 : (vf)(1.0f)) : F0;
    float4 s = P->shading;
    vf spec = s.z * shine(cosine, s.w);
    vf diffuse = s.x + s.y * cosine;
    vf m = g2 / (g2 + P->misc.x);              /* no normal in flat regions: fade lighting in */
    vf alpha = -expm1(-c.tau);
    Weight w;
    w.r = alpha * (c.r + (c.r * diffuse + spec - c.r) * m);
    w.g = alpha * (c.g + (c.g * diffuse + spec - c.g) * m);
    w.b = alpha * (c.b + (c.b * diffuse + spec - c.b) * m);
    w.a = alpha;
    return w;
}

typedef struct { vf r, g, b, depth, trans; } AccumP;

VR_INLINE AccumP accum_packet(void)
{
    AccumP a = {F0, F0, F0, F0, (vf)(1.0f)};
    return a;
}

/* Front to back on the lanes in mask m (see composite); the others are untouched.  The
 * transmittance is always exp(-depth); it is recomputed only when some lane's depth grew, so
 * transparent samples (most of them, where TVS pays) cost no exp, and the image is unchanged. */
VR_INLINE void composite_packet(AccumP *a, Weight w, Colour c, vi m)
{
    vf tau = c.tau;
    a->r = m ? a->r + a->trans * w.r : a->r;
    a->g = m ? a->g + a->trans * w.g : a->g;
    a->b = m ? a->b + a->trans * w.b : a->b;
    a->depth = m ? a->depth + tau : a->depth;
    if (any_lane(m & MASK(tau > 0.0f))) a->trans = exp(-a->depth);
}

VR_INLINE Weight no_weight(void)
{
    Weight w = {F0, F0, F0, F0};
    return w;
}

/* The weight on the lanes in mask m, zero on the others. */
VR_INLINE Weight keep_weight(Weight w, vi m)
{
    Weight k = {m ? w.r : F0, m ? w.g : F0, m ? w.b : F0, m ? w.a : F0};
    return k;
}

/* ERT's test per lane: the optical depth past the stop (P->misc.y, from the opacity threshold). */
#define OPAQUE_P(acc, P) MASK((acc).depth > (P)->misc.y)

/* TVS's test per lane: the classified opacity, or the thesis's raw value. */
#if TVS_TEST_VALUE
#define VISIBLE_P(s, c) ((s) > 0.0f)
#else
#define VISIBLE_P(s, c) ((c).tau > 0.0f)
#endif

/* Iteration delaying's sampling step (delay.cl, delay_group.cl): the lanes of `go` sample; a
 * transparent sample is composited and the lane advances, a visible one is held (its lane keeps its
 * i, its colour goes to *hc and the lane to *held) until the packet or group shades. */
VR_INLINE void sample_or_hold(Grid *G, const Params *P, __global const float4 *lut, vf x, vf y, vf z, vi go,
                              AccumP *acc, vi *i, vi *held, Colour *hc, vi *taken)
{
    Sample s = sample_packet(G, P, x, y, z);
    Colour c = classify_packet(lut, P, s);
    *taken += COUNT(go);
    vi lit = go & MASK(VISIBLE_P(s, c));
    vi dark = go & ~lit;
    composite_packet(acc, no_weight(), c, dark);
    *i = dark ? *i + 1 : *i;
    hc->r = lit ? c.r : hc->r; hc->g = lit ? c.g : hc->g; hc->b = lit ? c.b : hc->b;
    hc->tau = lit ? c.tau : hc->tau;
    *held |= lit;
}

VR_INLINE void write_packet(const Params *P, __global float4 *out, __global int4 *counters, int gx, int gy,
                            AccumP a, vi taken, vi shaded, vi skipped, vi stopped)
{
    uvf r, g, b, al;
    uvi t, s, k, e;
    r.v = a.r; g.v = a.g; b.v = a.b; al.v = -expm1(-a.depth);
    t.v = taken; s.v = shaded; k.v = skipped; e.v = stopped;
    for (int l = 0; l < LANES; ++l) {
        int x = gx + LANE_X(l), y = gy + LANE_Y(l);
        if (x >= P->rect.x || y >= P->rect.y) continue;
        out[(P->image.w + y) * P->image.x + P->image.z + x] = (float4)(r.a[l], g.a[l], b.a[l], al.a[l]);
        counters[y * P->rect.x + x] = (int4)(t.a[l], s.a[l], k.a[l], e.a[l]);
    }
}

#endif /* SHADING_MATERIAL */

/* Common prologue: one work-item per packet of PACKET_COLS x PACKET_ROWS pixels of the rect. */
#define PACKET_PROLOGUE                                                        \
    const Params PP = P_in;                                                    \
    const Params *P = &PP;                                                     \
    Grid GG = grid_init(vol, index, grad);                                     \
    Grid *G = &GG;                                                             \
    int gx = get_global_id(0) * PACKET_COLS, gy = get_global_id(1) * PACKET_ROWS; \
    if (gx >= P->rect.x || gy >= P->rect.y) return;                            \
    Packet k = cast_packet(P, gx, gy);                                         \
    float dt = P->origin.w;                                                    \
    AccumP acc = accum_packet();                                               \
    vi taken = V0, shaded = V0, skipped = V0, stopped = V0;                    \
    vi i = V0;

/* Sample points of every lane at its current index. */
#define PACKET_POINTS                                                          \
    vf t = k.t0 + (TO_VF(i) + 0.5f) * dt;                                      \
    vf x = k.ox + t * k.dx, y = k.oy + t * k.dy, z = k.oz + t * k.dz;

#define PACKET_EPILOGUE write_packet(P, out, counters, gx, gy, acc, taken, shaded, skipped, stopped);

#endif /* LANES_H */
