/* The dense layout: the volume's whole box, one value per voxel (x fastest).
 *
 * Included by lanes.h when LAYOUT_SPARSE=0; sparse.h defines the same three
 * names (Grid, sample_packet, region_packet) for the brick atlas, so `diff kernels/dense.h kernels/sparse.h` shows
 * exactly what the sparse layout changes: where a voxel is read from, and
 * which region empty space skipping tests and jumps.
 */
#ifndef DENSE_H
#define DENSE_H

/* Where the voxels are.  index is unused here (the host passes one int). */
typedef struct {
    __global const VOXEL_T *vol;
    __global const int *index;
} Grid;

VR_INLINE Grid grid_init(__global const VOXEL_T *vol, __global const int *index)
{
    Grid g = {vol, index};
    return g;
}

/* Lane-wise gather of voxels, mapped to 0..1. */
VR_INLINE vf gather(__global const VOXEL_T *vol, const Params *P, vi index)
{
    uvi i;
    uvf r;
    i.v = index;
    for (int l = 0; l < LANES; ++l) r.a[l] = to_unit(vol[i.a[l]], P);
    return r.v;
}

/* Clamp-to-edge trilinear read of a packet of points (see sample_at). */
VR_INLINE vf sample_packet(Grid *G, const Params *P, vf x, vf y, vf z)
{
    __global const VOXEL_T *vol = G->vol;
    int nx = P->dims.x, ny = P->dims.y, nz = P->dims.z;
    x = vmin(vmax(x, F0), (vf)(nx - 1));
    y = vmin(vmax(y, F0), (vf)(ny - 1));
    z = vmin(vmax(z, F0), (vf)(nz - 1));
    vi ix = TO_VI(x), iy = TO_VI(y), iz = TO_VI(z);
    vf wx = x - TO_VF(ix), wy = y - TO_VF(iy), wz = z - TO_VF(iz);
    vi sx = ix + 1 < nx ? V1 : V0;
    vi sy = iy + 1 < ny ? (vi)(nx) : V0;
    vi sz = iz + 1 < nz ? (vi)(nx * ny) : V0;
    vi b = (iz * ny + iy) * nx + ix;
    vf c000 = gather(vol, P, b), c100 = gather(vol, P, b + sx);
    vf c010 = gather(vol, P, b + sy), c110 = gather(vol, P, b + sy + sx);
    vf c001 = gather(vol, P, b + sz), c101 = gather(vol, P, b + sz + sx);
    vf c011 = gather(vol, P, b + sz + sy), c111 = gather(vol, P, b + sz + sy + sx);
    vf c00 = c000 + (c100 - c000) * wx, c10 = c010 + (c110 - c010) * wx;
    vf c01 = c001 + (c101 - c001) * wx, c11 = c011 + (c111 - c011) * wx;
    vf c0 = c00 + (c10 - c00) * wy, c1 = c01 + (c11 - c01) * wy;
    return FINISH_UNIT(c0 + (c1 - c0) * wz, P);
}

/* Brick of every lane's point (bricks cover [bB - 1/2, (b+1)B - 1/2)), and whether it is
 * visible: visible[] holds one flag per brick, from its range padded by one voxel each side.
 * Truncation is floor here: a negative quotient above -1 clamps to brick 0 anyway. */
VR_INLINE vi region_packet(Grid *G, const Params *P, __global const uchar *visible, vf x, vf y, vf z,
                           Region *r)
{
    float size = (float)P->rect.z;
    float inv = 1.0f / size;
    vi qx = TO_VI((x + 0.5f) * inv), qy = TO_VI((y + 0.5f) * inv), qz = TO_VI((z + 0.5f) * inv);
    vi bx = qx < 0 ? V0 : (qx > P->bricks.x - 1 ? (vi)(P->bricks.x - 1) : qx);
    vi by = qy < 0 ? V0 : (qy > P->bricks.y - 1 ? (vi)(P->bricks.y - 1) : qy);
    vi bz = qz < 0 ? V0 : (qz > P->bricks.z - 1 ? (vi)(P->bricks.z - 1) : qz);
    r->x = TO_VF(bx) * size - 0.5f;
    r->y = TO_VF(by) * size - 0.5f;
    r->z = TO_VF(bz) * size - 0.5f;
    r->size = (vf)(size);
    uvi b;
    b.v = (bz * P->bricks.y + by) * P->bricks.x + bx;
    uvi seen;
    for (int l = 0; l < LANES; ++l) seen.a[l] = visible[b.a[l]];
    return seen.v;
}

#endif /* DENSE_H */
