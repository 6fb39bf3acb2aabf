/* The sparse layout: stored bricks in an atlas, found through a two-level index.
 *
 * Included by lanes.h when LAYOUT_SPARSE=1 (docs/model.md, "Sparse layout").
 * vol holds slots of 9^3 values, [x][y][z] (z fastest, OpenVDB's order): a brick's own 8^3 and a one-voxel
 * apron on its + sides, so the eight corners of any trilinear read lie in the
 * slot of the brick holding floor(p); constant bricks point at a constant slot
 * and are read exactly like stored ones.  index holds the top table (one int
 * per 128^3 cell: a block number, or -(slot + 1) when the whole cell is one
 * constant), then the blocks of 16^3 brick slots.  Grid voxel = box voxel +
 * P->lead, rebased in integers after the floor.
 */
#ifndef SPARSE_H
#define SPARSE_H

#if GRADIENT_CELL
#error "GRADIENT_CELL is built for the dense layout only (bench/limit.py's ladder)"
#endif

typedef struct {
    __global const VOXEL_T *vol;  /* slots of 9^3 values */
    __global const int *index;    /* top table, then blocks */
#if SHADING_MATERIAL
    __global const GRAD_T *grad;  /* the material model's shadow and ambient volumes (material.h) */
#endif
} Grid;

/* grad is unused by the transfer function: the atlas has no gradient volume (its one-sided apron
 * holds no -1 neighbours). */
VR_INLINE Grid grid_init(__global const VOXEL_T *vol, __global const int *index, __global const GRAD_T *grad)
{
#if SHADING_MATERIAL
    Grid g = {vol, index, grad};
#else
    Grid g = {vol, index};
#endif
    return g;
}

/* Lane-wise gather of index entries. */
VR_INLINE vi gather_index(__global const int *index, vi at)
{
    uvi i;
    i.v = at;
#define INDEX_LANE(l) index[i.a[l]]
    return LANE_VECTOR(vi, INDEX_LANE);
#undef INDEX_LANE
}

/* Slot of the brick holding each lane's grid voxel (gx, gy, gz); *uniform: its whole cell is that
 * slot.  The address arithmetic runs on whole vectors; only the two loads go lane by lane. */
VR_INLINE vi slot_packet(const Grid *G, const Params *P, vi gx, vi gy, vi gz, vi *uniform)
{
    vi cell = ((gz >> 7) * P->cells.y + (gy >> 7)) * P->cells.x + (gx >> 7);
    vi e = gather_index(G->index, cell);
    vi brick = (((gz >> 3) & 15) * 16 + ((gy >> 3) & 15)) * 16 + ((gx >> 3) & 15);
    vi in_cell = MASK(e < 0);
    /* a uniform cell re-reads its own top entry: a valid address whether or not blocks exist */
    vi entry = gather_index(G->index, in_cell ? cell : P->cells.w + e * 4096 + brick);
    *uniform = in_cell;
    return in_cell ? -e - 1 : entry;
}

/* Clamp-to-edge trilinear read of a packet of points: the same clamp, weights and
 * arithmetic as dense.h, the corners read from the slot of floor(p) (slot_cell).  Stored
 * voxels beyond the box hold the nearest box voxel, so no edge stride is needed. */
VR_INLINE Cell slot_cell(const Grid *G, const Params *P, vf x, vf y, vf z)
{
    vi ix, iy, iz;
    Cell q = clamped_cell(P->dims.x, P->dims.y, P->dims.z, x, y, z, &ix, &iy, &iz);
    vi gx = ix + P->lead.x, gy = iy + P->lead.y, gz = iz + P->lead.z;
    vi uniform;
    vi slot = slot_packet(G, P, gx, gy, gz, &uniform);
    q.b = slot * 729 + ((gx & 7) * 9 + (gy & 7)) * 9 + (gz & 7);
    q.sx = (vi)(81); q.sy = (vi)(9); q.sz = (vi)(1);   /* the strides in a slot */
    return q;
}

VR_INLINE vf sample_packet(const Grid *G, const Params *P, vf x, vf y, vf z)
{
    Cell q = slot_cell(G, P, x, y, z);
    __global const VOXEL_T *vol = G->vol;
    vi b = q.b;
    vf c000 = gather(vol, P, b), c100 = gather(vol, P, b + 81);
    vf c010 = gather(vol, P, b + 9), c110 = gather(vol, P, b + 90);
    vf c001 = gather(vol, P, b + 1), c101 = gather(vol, P, b + 82);
    vf c011 = gather(vol, P, b + 10), c111 = gather(vol, P, b + 91);
    return FINISH_UNIT(trilerp(c000, c100, c010, c110, c001, c101, c011, c111, &q), P);
}

/* The material model's cell of every grid at the lanes' points (material.h): the slot's. */
VR_INLINE Cell sample_cell(const Grid *G, const Params *P, vf x, vf y, vf z)
{
    return slot_cell(G, P, x, y, z);
}

/* Gradient per smallest voxel by central differences: six trilinear reads (docs/model.md, "Shading"). */
VR_INLINE void gradient_packet(const Grid *G, const Params *P, vf x, vf y, vf z, vf *gx, vf *gy, vf *gz)
{
    *gx = (sample_packet(G, P, x + 1.0f, y, z) - sample_packet(G, P, x - 1.0f, y, z)) * P->grad.x;
    *gy = (sample_packet(G, P, x, y + 1.0f, z) - sample_packet(G, P, x, y - 1.0f, z)) * P->grad.y;
    *gz = (sample_packet(G, P, x, y, z + 1.0f) - sample_packet(G, P, x, y, z - 1.0f)) * P->grad.z;
}

/* The region of every lane's point for empty space skipping, and whether it is visible.
 * A read at p touches only the slot of floor(p), so the region is the brick holding
 * floor(p): [8b - lead, 8b + 8 - lead) in box index coordinates, and visible[] holds one
 * flag per slot from its 9^3 values.  A point in an invisible uniform cell gets the
 * whole cell, [128c - lead, 128c + 128 - lead): empty space is jumped a cell at a time. */
VR_INLINE vi region_packet(const Grid *G, const Params *P, __global const uchar *visible, vf x, vf y, vf z,
                           Region *r)
{
    x = vmin(vmax(x, F0), (vf)(P->dims.x - 1));
    y = vmin(vmax(y, F0), (vf)(P->dims.y - 1));
    z = vmin(vmax(z, F0), (vf)(P->dims.z - 1));
    vi gx = TO_VI(x) + P->lead.x, gy = TO_VI(y) + P->lead.y, gz = TO_VI(z) + P->lead.z;
    vi uniform;
    uvi slot;
    slot.v = slot_packet(G, P, gx, gy, gz, &uniform);
#define SEEN_LANE(l) ((int)visible[slot.a[l]])
    vi seen = LANE_VECTOR(vi, SEEN_LANE);
#undef SEEN_LANE
    vi whole = uniform & MASK(seen == 0);
    vi mask = whole ? (vi)(~127) : (vi)(~7);
    r->x = TO_VF((gx & mask) - P->lead.x);
    r->y = TO_VF((gy & mask) - P->lead.y);
    r->z = TO_VF((gz & mask) - P->lead.z);
    r->size = whole ? (vf)(128.0f) : (vf)(8.0f);
    return seen;
}

#endif /* SPARSE_H */
