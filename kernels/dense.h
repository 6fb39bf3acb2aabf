/* The dense layout: the volume's whole box, one value per voxel (x fastest).
 *
 * Included by lanes.h when LAYOUT_SPARSE=0; sparse.h defines the same three
 * names (Grid, sample_packet, region_packet) for the brick atlas, so `diff kernels/dense.h kernels/sparse.h` shows
 * exactly what the sparse layout changes: where a voxel is read from, and
 * which region empty space skipping tests and jumps.
 */
#ifndef DENSE_H
#define DENSE_H

#if GRADIENT_FUSED && !(GRADIENT_VOLUME && GRAD_INT && defined(__ENDIAN_LITTLE__))
#error "GRADIENT_FUSED needs a short4 gradient volume on a little-endian device"
#endif
#if GRADIENT_CELL && (GRADIENT_VOLUME || GRADIENT_FUSED)
#error "GRADIENT_CELL reads no gradient volume"
#endif

/* Where the voxels are.  index is unused here (the host passes one int); grad is the gradient
 * volume when GRADIENT_VOLUME (one unused element otherwise).  With fused records the Grid also
 * keeps the last sample's eight corner records, for the shading of the same point. */
typedef struct {
    __global const VOXEL_T *vol;
    __global const int *index;
    __global const GRAD_T *grad;
#if GRADIENT_FUSED
    vi lo[8], hi[8];   /* per corner (sample_packet's order): (gx | gy << 16, gz | value << 16) */
#endif
#if GRADIENT_CELL
    vf corner[8];      /* the last sample's eight corner values (to_unit's), for its cell's own gradient */
#endif
} Grid;

VR_INLINE Grid grid_init(__global const VOXEL_T *vol, __global const int *index, __global const GRAD_T *grad)
{
    Grid g = {vol, index, grad};
    return g;
}

/* The cell of a clamp-to-edge trilinear read (see sample_at) in the box: lanes.h's point_cell. */
VR_INLINE Cell cell_packet(const Params *P, vf x, vf y, vf z)
{
    return point_cell(P->dims.x, P->dims.y, P->dims.z, x, y, z);
}

/* The material model's cell of every grid at the lanes' points (material.h): the box's. */
VR_INLINE Cell sample_cell(const Grid *G, const Params *P, vf x, vf y, vf z)
{
    return cell_packet(P, x, y, z);
}

/* A vector of every lane's 8-byte record (x | y << 16, z | w << 16 on a little-endian device), built
 * from the lanes' loads in registers (lanes.h, LANE_VECTOR) and split into its two words on whole
 * vectors: one 64-bit insert per lane instead of two 32-bit ones.  The fused records of the 16-bit
 * CTs read x1.2 to x1.3 faster this way than through a union (FAST, AUTO, TVS, BVR; PoCL on the EPYC),
 * where two vectors of 32-bit words built in registers were slower than the union. */
#if LANES == 1
typedef ulong vl;
#define VL_TO_VI(x) ((int)(x))
#elif LANES == 4
typedef ulong4 vl;
#define VL_TO_VI(x) __builtin_convertvector((x), int4)
#elif LANES == 8
typedef ulong8 vl;
#define VL_TO_VI(x) __builtin_convertvector((x), int8)
#else
typedef ulong16 vl;
#define VL_TO_VI(x) __builtin_convertvector((x), int16)
#endif

/* Every lane's record at index, as its two words (see vl). */
VR_INLINE void gather_records(__global const ulong *records, vi index, vi *lo, vi *hi)
{
    uvi i;
    i.v = index;
#define RECORD_LANE(l) records[i.a[l]]
    vl r = LANE_VECTOR(vl, RECORD_LANE);
#undef RECORD_LANE
    *lo = VL_TO_VI(r);
    *hi = VL_TO_VI(r >> 32);
}

#if GRADIENT_FUSED
/* The eight corner records of every lane's cell, into the Grid: one 8-byte load per corner and
 * lane, the same load the gradient read makes, so the sample and the shading of the same point
 * share them.  Only the loads go lane by lane. */
VR_INLINE void load_records(Grid *G, const Cell *q)
{
    __global const ulong *g8 = (__global const ulong *)G->grad;
    vi b = q->b;
    vi corner[8] = {b, b + q->sx, b + q->sy, b + q->sy + q->sx,
                    b + q->sz, b + q->sz + q->sx, b + q->sz + q->sy, b + q->sz + q->sy + q->sx};
    for (int c = 0; c < 8; ++c) gather_records(g8, corner[c], &G->lo[c], &G->hi[c]);
}

/* A record's raw value: the top 16 bits of its second word, with VOXEL_T's sign. */
#if VOXEL_SIGNED
#define RECORD_VALUE(h) TO_VF((h) >> 16)
#else
#define RECORD_VALUE(h) TO_VF(((h) >> 16) & (vi)(0xffff))
#endif
#endif

/* Clamp-to-edge trilinear read of a packet of points (see sample_at). */
VR_INLINE vf sample_packet(Grid *G, const Params *P, vf x, vf y, vf z)
{
    Cell q = cell_packet(P, x, y, z);
#if GRADIENT_FUSED
    load_records(G, &q);
    return FINISH_UNIT(trilerp(RECORD_VALUE(G->hi[0]), RECORD_VALUE(G->hi[1]), RECORD_VALUE(G->hi[2]),
                               RECORD_VALUE(G->hi[3]), RECORD_VALUE(G->hi[4]), RECORD_VALUE(G->hi[5]),
                               RECORD_VALUE(G->hi[6]), RECORD_VALUE(G->hi[7]), &q), P);
#else
    __global const VOXEL_T *vol = G->vol;
    vi b = q.b;
    vf c000 = gather(vol, P, b), c100 = gather(vol, P, b + q.sx);
    vf c010 = gather(vol, P, b + q.sy), c110 = gather(vol, P, b + q.sy + q.sx);
    vf c001 = gather(vol, P, b + q.sz), c101 = gather(vol, P, b + q.sz + q.sx);
    vf c011 = gather(vol, P, b + q.sz + q.sy), c111 = gather(vol, P, b + q.sz + q.sy + q.sx);
#if GRADIENT_CELL
    G->corner[0] = c000; G->corner[1] = c100; G->corner[2] = c010; G->corner[3] = c110;
    G->corner[4] = c001; G->corner[5] = c101; G->corner[6] = c011; G->corner[7] = c111;
#endif
    return FINISH_UNIT(trilerp(c000, c100, c010, c110, c001, c101, c011, c111, &q), P);
#endif
}

#if GRADIENT_VOLUME
/* One corner of the gradient volume per lane, as three vectors of floats.  Only the loads go lane
 * by lane; unpacking and conversion run on whole vectors (per lane they cost more than the loads). */
typedef struct { vf x, y, z; } Vec3;

#if GRAD_INT
/* A short4 record's differences, from its two words (x | y << 16, z | w << 16), on whole vectors. */
VR_INLINE Vec3 unpack_short4(vi lo, vi hi)
{
    Vec3 r = {TO_VF((lo << 16) >> 16), TO_VF(lo >> 16), TO_VF((hi << 16) >> 16)};
    return r;
}
#endif

VR_INLINE Vec3 gather_gradient(__global const GRAD_T *grad, vi index)
{
    uvi i;
    i.v = index;
#if GRAD_PACKED   /* three signed 10-bit fields, x lowest: shift each to the top, then back with its sign */
#define WORD_LANE(l) ((int)grad[i.a[l]])
    vi w = LANE_VECTOR(vi, WORD_LANE);
#undef WORD_LANE
    Vec3 r = {TO_VF((w << 22) >> 22), TO_VF((w << 12) >> 22), TO_VF((w << 2) >> 22)};
#elif GRAD_INT && defined(__ENDIAN_LITTLE__)
    /* One 8-byte load per lane, (x | y << 16, z | w << 16), the fields split on whole vectors: three
     * 2-byte loads per lane cost more (abdomen CT: FAST x1.10, BVR x1.06, the same image, PoCL on Zen). */
    vi lo, hi;
    gather_records((__global const ulong *)grad, index, &lo, &hi);
    Vec3 r = unpack_short4(lo, hi);
#else
    GRAD_T g[LANES];
    for (int l = 0; l < LANES; ++l) g[l] = grad[i.a[l]];
#if GRAD_INT   /* short components, widened to each lane's int */
#define GRAD_X(l) ((int)g[l].x)
#define GRAD_Y(l) ((int)g[l].y)
#define GRAD_Z(l) ((int)g[l].z)
    Vec3 r = {TO_VF(LANE_VECTOR(vi, GRAD_X)), TO_VF(LANE_VECTOR(vi, GRAD_Y)), TO_VF(LANE_VECTOR(vi, GRAD_Z))};
#else
#define GRAD_X(l) g[l].x
#define GRAD_Y(l) g[l].y
#define GRAD_Z(l) g[l].z
    Vec3 r = {LANE_VECTOR(vf, GRAD_X), LANE_VECTOR(vf, GRAD_Y), LANE_VECTOR(vf, GRAD_Z)};
#endif
#undef GRAD_X
#undef GRAD_Y
#undef GRAD_Z
#endif
    return r;
}

/* How much of the voxel-centre difference the six reads see at a point outside the outer voxel
 * centres (index coordinate a in [-1/2, 0) or (n - 1, n - 1/2]): there the read at a - 1 (or a + 1)
 * is clamped to the face, so the difference is (a + 1) (or n - a) times the face voxel's. */
VR_INLINE vf border_share(vf a, int n)
{
    return vmax(vmin(vmin(a + 1.0f, (vf)(n) - a), (vf)(1.0f)), F0);
}
#endif

/* Gradient per smallest voxel by central differences (docs/model.md, "Shading").  With a gradient
 * volume it is one trilinear read of the voxels' own central differences: trilinear interpolation
 * commutes with a shift by one voxel, so inside the box this is the six reads' gradient exactly (to
 * float rounding), and border_share restores their clamp in the outer half voxel. */
VR_INLINE void gradient_packet(Grid *G, const Params *P, vf x, vf y, vf z, vf *gx, vf *gy, vf *gz)
{
#if GRADIENT_CELL
    /* Not the model's gradient: the gradient of the trilinear interpolant itself, from the eight
     * corners the sample at this point just read (every variant shades a lane at the point of its
     * last sample_packet), so no read at all.  It is one-sided within a cell where central differences
     * span two, so it follows the voxels' noise; only bench/limit.py builds it, to measure what the
     * gradient's reads cost and what leaving them out does to the image.  Outside the outer voxel
     * centres the clamped read is flat along that axis. */
    Cell q = cell_packet(P, x, y, z);
    const vf *c = G->corner;
    vf ex0 = c[1] - c[0], ex1 = c[3] - c[2], ex2 = c[5] - c[4], ex3 = c[7] - c[6];   /* along x */
    vf ey0 = c[2] - c[0], ey1 = c[3] - c[1], ey2 = c[6] - c[4], ey3 = c[7] - c[5];   /* along y */
    vf ez0 = c[4] - c[0], ez1 = c[5] - c[1], ez2 = c[6] - c[2], ez3 = c[7] - c[3];   /* along z */
    vf dx0 = ex0 + (ex1 - ex0) * q.wy, dx1 = ex2 + (ex3 - ex2) * q.wy;
    vf dy0 = ey0 + (ey1 - ey0) * q.wx, dy1 = ey2 + (ey3 - ey2) * q.wx;
    vf dz0 = ez0 + (ez1 - ez0) * q.wx, dz1 = ez2 + (ez3 - ez2) * q.wx;
#if VOXEL_FLOAT || VOXEL_WINDOWED
    float slope = 1.0f;
#else
    float slope = P->misc.z;   /* FINISH_UNIT's: raw units to 0..1 */
#endif
    /* d/dx per index unit, to per smallest voxel in world space: the six reads' central difference
     * (s(x + 1) - s(x - 1)) spacing.w / (2 spacing.x) of a linear field */
    vi inx = MASK(x >= 0.0f) & MASK(x <= (float)(P->dims.x - 1));
    vi iny = MASK(y >= 0.0f) & MASK(y <= (float)(P->dims.y - 1));
    vi inz = MASK(z >= 0.0f) & MASK(z <= (float)(P->dims.z - 1));
    *gx = inx ? (dx0 + (dx1 - dx0) * q.wz) * (slope * P->spacing.w / P->spacing.x) : F0;
    *gy = iny ? (dy0 + (dy1 - dy0) * q.wz) * (slope * P->spacing.w / P->spacing.y) : F0;
    *gz = inz ? (dz0 + (dz1 - dz0) * q.wy) * (slope * P->spacing.w / P->spacing.z) : F0;
#elif GRADIENT_VOLUME
    Cell q = cell_packet(P, x, y, z);
#if GRADIENT_FUSED
    /* The records of the sample at this point are still in the Grid: every variant shades a lane
     * at the point its last sample_packet read (DELAY's held lanes do not move until shaded; the
     * lanes that moved on are masked out of the shading), so nothing is loaded again. */
    Vec3 c000 = unpack_short4(G->lo[0], G->hi[0]), c100 = unpack_short4(G->lo[1], G->hi[1]);
    Vec3 c010 = unpack_short4(G->lo[2], G->hi[2]), c110 = unpack_short4(G->lo[3], G->hi[3]);
    Vec3 c001 = unpack_short4(G->lo[4], G->hi[4]), c101 = unpack_short4(G->lo[5], G->hi[5]);
    Vec3 c011 = unpack_short4(G->lo[6], G->hi[6]), c111 = unpack_short4(G->lo[7], G->hi[7]);
#else
    __global const GRAD_T *g = G->grad;
    vi b = q.b;
    Vec3 c000 = gather_gradient(g, b), c100 = gather_gradient(g, b + q.sx);
    Vec3 c010 = gather_gradient(g, b + q.sy), c110 = gather_gradient(g, b + q.sy + q.sx);
    Vec3 c001 = gather_gradient(g, b + q.sz), c101 = gather_gradient(g, b + q.sz + q.sx);
    Vec3 c011 = gather_gradient(g, b + q.sz + q.sy), c111 = gather_gradient(g, b + q.sz + q.sy + q.sx);
#endif
    *gx = trilerp(c000.x, c100.x, c010.x, c110.x, c001.x, c101.x, c011.x, c111.x, &q)
          * (border_share(x, P->dims.x) * P->grad.x);
    *gy = trilerp(c000.y, c100.y, c010.y, c110.y, c001.y, c101.y, c011.y, c111.y, &q)
          * (border_share(y, P->dims.y) * P->grad.y);
    *gz = trilerp(c000.z, c100.z, c010.z, c110.z, c001.z, c101.z, c011.z, c111.z, &q)
          * (border_share(z, P->dims.z) * P->grad.z);
#else
    *gx = (sample_packet(G, P, x + 1.0f, y, z) - sample_packet(G, P, x - 1.0f, y, z)) * P->grad.x;
    *gy = (sample_packet(G, P, x, y + 1.0f, z) - sample_packet(G, P, x, y - 1.0f, z)) * P->grad.y;
    *gz = (sample_packet(G, P, x, y, z + 1.0f) - sample_packet(G, P, x, y, z - 1.0f)) * P->grad.z;
#endif
}

/* Region of every lane's point and whether it is visible, coarse level first.  Bricks cover
 * [bB - 1/2, (b+1)B - 1/2): visible[] holds one flag per brick (from its range padded by one voxel
 * each side), then one per macrocell of M^3 bricks (M = 1 << bricks.w; visible when any of its
 * bricks is).  A point in an invisible macrocell gets the whole macrocell, so empty space is left
 * a macrocell at a time; otherwise its brick.  Truncation is floor here: a negative quotient above
 * -1 clamps to brick 0 anyway. */
VR_INLINE vi region_packet(Grid *G, const Params *P, __global const uchar *visible, vf x, vf y, vf z,
                           Region *r)
{
    float size = (float)P->rect.z;
    float inv = 1.0f / size;
    vi qx = TO_VI((x + 0.5f) * inv), qy = TO_VI((y + 0.5f) * inv), qz = TO_VI((z + 0.5f) * inv);
    vi bx = qx < 0 ? V0 : (qx > P->bricks.x - 1 ? (vi)(P->bricks.x - 1) : qx);
    vi by = qy < 0 ? V0 : (qy > P->bricks.y - 1 ? (vi)(P->bricks.y - 1) : qy);
    vi bz = qz < 0 ? V0 : (qz > P->bricks.z - 1 ? (vi)(P->bricks.z - 1) : qz);
    int shift = P->bricks.w, m = 1 << shift;
    int mx = (P->bricks.x + m - 1) >> shift, my = (P->bricks.y + m - 1) >> shift;
    uvi b, c;
    b.v = (bz * P->bricks.y + by) * P->bricks.x + bx;
    c.v = P->bricks.x * P->bricks.y * P->bricks.z + (((bz >> shift) * my + (by >> shift)) * mx + (bx >> shift));
    int cs[LANES], bs[LANES];   /* per lane: its macrocell's flag, then its brick's */
    for (int l = 0; l < LANES; ++l) {
        cs[l] = visible[c.a[l]];
        bs[l] = cs[l] ? visible[b.a[l]] : 0;
    }
#define COARSE_LANE(l) cs[l]
#define SEEN_LANE(l) bs[l]
    vi coarse = LANE_VECTOR(vi, COARSE_LANE), seen = LANE_VECTOR(vi, SEEN_LANE);
#undef COARSE_LANE
#undef SEEN_LANE
    vi whole = MASK(coarse == 0);
    vi mask = whole ? (vi)(~(m - 1)) : (vi)(~0);
    float msize = size * (float)m;
    r->x = TO_VF(bx & mask) * size - 0.5f;
    r->y = TO_VF(by & mask) * size - 0.5f;
    r->z = TO_VF(bz & mask) * size - 0.5f;
    r->size = whole ? (vf)(msize) : (vf)(size);
    return seen;
}

#endif /* DENSE_H */
