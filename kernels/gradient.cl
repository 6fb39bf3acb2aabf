/* The gradient volume of the dense layout: each voxel's central differences, built once per
 * volume on the device (addon/core/render/gradients.py) and read by dense.h's gradient_packet.
 *
 * Neighbours are clamped to the box, as the six-read gradient's clamped reads see them, so the
 * trilinear interpolation of these differences is that gradient (docs/model.md, "Shading").
 *   -DGRAD_T=short4: raw integer differences (exact: the host checks they fit), scaled to 0..1
 *                    units by the shading with the value scale;
 *   -DGRAD_T=float4: differences of the 0..1 values (float storage, or a window that clamps
 *                    each voxel, which only the unit values see).
 * With -DGRADIENT_FUSED=1 (short4 of a short, ushort or uchar volume; -DVOXEL_BYTES=1 or 2) w holds
 * the voxel's own value (its 16 bits, or the 8 bits widened), so the renderers read a sample's
 * values from these records and reuse them for its shading.
 * NaN voxels give NaN differences, so the shading's "a NaN neighbour: no normal" still holds.
 */
#include "volray.h"

#ifndef GRAD_RAW
#define GRAD_RAW 0
#endif
#ifndef GRAD_PACKED
#define GRAD_PACKED 0
#endif

#if GRAD_RAW
#define DIFF(a, b) ((int)(a) - (int)(b))
#else
#define DIFF(a, b) (to_unit((a), P) - to_unit((b), P))
#endif

__kernel void gradient(__global const VOXEL_T *vol, const Params P_in, __global GRAD_T *grad)
{
    const Params PP = P_in;
    const Params *P = &PP;
    int x = get_global_id(0), y = get_global_id(1), z = get_global_id(2);
    int nx = P->dims.x, ny = P->dims.y, nz = P->dims.z;
    if (x >= nx || y >= ny || z >= nz) return;
    int row = nx, slice = nx * ny;
    int at = (z * ny + y) * nx + x;
    int xm = x > 0 ? at - 1 : at, xp = x + 1 < nx ? at + 1 : at;
    int ym = y > 0 ? at - row : at, yp = y + 1 < ny ? at + row : at;
    int zm = z > 0 ? at - slice : at, zp = z + 1 < nz ? at + slice : at;
#if GRAD_PACKED
    uint gx = (uint)DIFF(vol[xp], vol[xm]) & 1023u, gy = (uint)DIFF(vol[yp], vol[ym]) & 1023u;
    uint gz = (uint)DIFF(vol[zp], vol[zm]) & 1023u;
    grad[at] = gx | gy << 10 | gz << 20;
#else
    GRAD_T g;
    g.x = DIFF(vol[xp], vol[xm]);
    g.y = DIFF(vol[yp], vol[ym]);
    g.z = DIFF(vol[zp], vol[zm]);
#if GRADIENT_FUSED && VOXEL_BYTES == 1
    g.w = (short)vol[at];      /* an 8-bit value, 0..255 */
#elif GRADIENT_FUSED
    g.w = as_short(vol[at]);   /* the raw bits; dense.h unpacks them with VOXEL_T's sign */
#else
    g.w = 0;
#endif
    grad[at] = g;
#endif
}
