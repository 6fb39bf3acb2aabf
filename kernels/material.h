/* The material model's four steps (docs/model.md, "The material model"), included by lanes.h when
 * SHADING_MATERIAL=1 in place of the transfer function's: the same names (Sample, Colour, Weight,
 * classify_packet, shade_packet, composite_packet, OPAQUE_P, VISIBLE_P), so every variant's loop runs
 * under either model and `diff tvs.cl rbdv.cl` still shows only the branch distribution.
 *
 *   sample    every grid the material reads, trilinear at the same position (one cell, C channels);
 *   classify  the material's coefficients there (MATERIAL_EVAL, generated per material by
 *             addon/core/look/expressions.py and prepended to the source): scattering, extinction and
 *             emission per unit length, and the step's optical depth, per colour channel;
 *   shade     single scattering of every light (its irradiance, its shadow volume, the phase) and the
 *             world's ambient term (its occlusion volume), times the scattering coefficient;
 *   composite front to back, per colour channel: T (E + shade) (1 - exp(-tau)) / sigma_t, T *= exp(-tau).
 *
 * A sample is transparent (TVS skips its shading) when its extinction is zero in every channel; its
 * emission is still composited.  The host's tables (addon/core/render/material_scene.py):
 *   lut       the material table M: per volume a block at P->lead.w (its lights in its own frame, the
 *             world, the space factor, the channel stride, the ambient and shadow volumes' places);
 *   grad      the lighting volumes (shadows, the world's occlusion, the glow) from float `base`s on:
 *             optical depth in LIGHT_COLOURS colours (1 where every shadow's and occlusion's three
 *             agreed at every point, a grey extinction: one float a point; else a float4), the glow a
 *             float4 of radiance; a volume's occlusion and glow share one record a point (both the
 *             same points): (depth, glow r, g, b) when grey, else two float4;
 *   vol       the channels, channel-major: channel c of a value at index i is vol[c * stride + i].
 */
#ifndef MATERIAL_H
#define MATERIAL_H

#ifndef MATERIAL_CHANNELS
#define MATERIAL_CHANNELS 1
#endif
#ifndef MATERIAL_EVAL
#define MATERIAL_EVAL(id, k, s, o) do { } while (0)
#endif

/* ------------------------------------------------------- the material table */

/* Per volume, at M + P->lead.w (float4 units; ints are stored as their bits):
 *   [0] ints:   lights, the world's occlusion volume's base (a float index; -1: none), channel stride,
 *               material id
 *   [1] floats: world radiance r, g, b; anisotropy g
 *   [2] floats: space factor (coefficients per local unit), world units per local unit, 1 / shadow cell
 *               along x, along y (the shadow volumes' grid points sit every cell index voxels)
 *   [3] ints:   ambient volume points x, y, z; the glow volume's base (-1: none; the occlusion's points)
 *   [4] floats: 1 / shadow cell along z, 1 / ambient cell x, y, z
 *   [5] ints:   1 where the occlusion and the glow share their records; unused
 *   then 5 per light, then the material's numbers (its inputs' values, its ramps' stops: what
 *   MATERIAL_EVAL reads as (k)[i], so an edited value reuses the built kernel), four a row.
 *   [0] floats: position (local; a sun: towards it), kind (0 sun, 1 point, 2 spot, 3 area)
 *   [1] floats: strength r, g, b times 1 / (4 pi) (point, spot) or 1 / pi (area); shadows on (1) or off
 *   [2] floats: the axis it shines along (local, unit), cos(spot size / 2)
 *   [3] floats: 1 / ((1 - cos(size / 2)) blend) (0: a hard cone); unused
 *   [4] ints:   the shadow volume's base (a float index; -1: none), points x, y, z
 */
#define MAT_HEADER 6
#ifndef LIGHT_COLOURS
#define LIGHT_COLOURS 3
#endif
#define MAT_PER_LIGHT 5

/* ------------------------------------------------------- Cycles' safe math, on vf */

VR_INLINE vf m_step(vi c) { return c ? (vf)(1.0f) : F0; }
VR_INLINE vf m_clamp01(vf a) { return vmin(vmax(a, F0), (vf)(1.0f)); }
VR_INLINE vf m_ease(vf w) { return w * w * (3.0f - 2.0f * w); }
VR_INLINE vf m_safe_div(vf a, vf b) { return b != 0.0f ? a / (b != 0.0f ? b : (vf)(1.0f)) : F0; }
VR_INLINE vf m_safe_sqrt(vf a) { return sqrt(vmax(a, F0)); }
VR_INLINE vf m_safe_inverse_sqrt(vf a) { return a > 0.0f ? rsqrt(a > 0.0f ? a : (vf)(1.0f)) : F0; }
VR_INLINE vf m_safe_asin(vf a) { return fabs(a) <= 1.0f ? asin(vmin(vmax(a, (vf)(-1.0f)), (vf)(1.0f))) : F0; }
VR_INLINE vf m_safe_acos(vf a) { return fabs(a) <= 1.0f ? acos(vmin(vmax(a, (vf)(-1.0f)), (vf)(1.0f))) : F0; }
VR_INLINE vf m_safe_pow(vf a, vf b)
{
    vi bad = MASK(a < 0.0f) & MASK(b != trunc(b));
    return bad ? F0 : pow(bad ? (vf)(1.0f) : a, b);
}
VR_INLINE vf m_safe_log(vf a, vf b)
{
    vi ok = MASK(a > 0.0f) & MASK(b > 0.0f);
    vf lb = log(ok ? b : (vf)(2.0f));
    return ok ? log(ok ? a : (vf)(1.0f)) / (lb != 0.0f ? lb : (vf)(1.0f)) : F0;
}
VR_INLINE vf m_safe_mod(vf a, vf b) { return b != 0.0f ? fmod(a, b != 0.0f ? b : (vf)(1.0f)) : F0; }
VR_INLINE vf m_floored_mod(vf a, vf b)
{
    vf s = b != 0.0f ? b : (vf)(1.0f);
    return b != 0.0f ? a - floor(a / s) * b : F0;
}
VR_INLINE vf m_snap(vf a, vf b) { return b != 0.0f ? floor(a / (b != 0.0f ? b : (vf)(1.0f))) * b : F0; }
VR_INLINE vf m_pingpong(vf a, vf b) { return b != 0.0f ? fabs(m_floored_mod(a - b, 2.0f * b) - b) : F0; }
VR_INLINE vf m_wrap(vf v, vf hi, vf lo)
{
    vf span = hi - lo;
    return span != 0.0f ? v - span * floor((v - lo) / (span != 0.0f ? span : (vf)(1.0f))) : lo;
}
VR_INLINE vf m_smooth_min(vf a, vf b, vf c)
{
    vf h = vmax(c - fabs(a - b), F0) / (c != 0.0f ? c : (vf)(1.0f));
    return c != 0.0f ? vmin(a, b) - h * h * h * c * (1.0f / 6.0f) : vmin(a, b);
}
VR_INLINE vf m_smoothstep(vf e0, vf e1, vf x)
{
    vf t = m_clamp01(m_safe_div(x - e0, e1 - e0));
    return x < e0 ? F0 : (x >= e1 ? (vf)(1.0f) : t * t * (3.0f - 2.0f * t));
}
VR_INLINE vf m_smootherstep(vf e0, vf e1, vf x)
{
    vf t = m_clamp01(m_safe_div(x - e0, e1 - e0));
    return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f);
}
/* Blender's Map Range (float): mode 0 linear, 1 stepped, 2 smoothstep, 3 smootherstep. */
VR_INLINE vf m_map_range(vf v, vf fmin, vf fmax, vf tmin, vf tmax, vf steps, int mode, int clamp)
{
    vf factor;
    if (mode == 0) {
        factor = m_safe_div(v - fmin, fmax - fmin);
    } else if (mode == 1) {
        factor = m_safe_div(v - fmin, fmax - fmin);
        factor = steps > 0.0f ? floor(factor * (steps + 1.0f)) / (steps > 0.0f ? steps : (vf)(1.0f)) : F0;
    } else if (mode == 2) {
        factor = fmin > fmax ? 1.0f - m_smoothstep(fmax, fmin, v) : m_smoothstep(fmin, fmax, v);
    } else {
        factor = fmin > fmax ? 1.0f - m_smootherstep(fmax, fmin, v) : m_smootherstep(fmin, fmax, v);
    }
    vf r = tmin + factor * (tmax - tmin);
    if (clamp && mode <= 1) r = tmin > tmax ? vmin(vmax(r, tmax), tmin) : vmin(vmax(r, tmin), tmax);
    return r;
}

/* Cycles' blackbody colour (svm_math_blackbody_color_rec709; tables from addon/core/look/blackbody.py),
 * channel k of each lane's temperature in K. */
__constant float BB_BREAKS[6] = {965.0f, 1167.0f, 1449.0f, 1902.0f, 3315.0f, 6365.0f};
__constant float BB_R[7][3] = {
    {1.61919106e+03f, -2.05010916e-03f, 5.02995757e+00f}, {2.48845471e+03f, -1.11330907e-03f, 3.22621544e+00f},
    {3.34143193e+03f, -4.86551192e-04f, 1.76486769e+00f}, {4.09461742e+03f, -1.27446582e-04f, 7.25731635e-01f},
    {4.67028036e+03f, 2.91258199e-05f, 1.26703442e-01f}, {4.59509185e+03f, 2.87495649e-05f, 1.50345020e-01f},
    {3.78717450e+03f, 9.35907826e-06f, 3.99075871e-01f}};
__constant float BB_G[7][3] = {
    {-4.88999748e+02f, 6.04330754e-04f, -7.55807526e-02f}, {-7.55994277e+02f, 3.16730098e-04f, 4.78306139e-01f},
    {-1.02363977e+03f, 1.20223470e-04f, 9.36662319e-01f}, {-1.26571316e+03f, 4.87340896e-06f, 1.27054498e+00f},
    {-1.42529332e+03f, -4.01150431e-05f, 1.43972784e+00f}, {-1.17554822e+03f, -2.16378048e-05f, 1.30408023e+00f},
    {-5.00799571e+02f, -4.59832026e-06f, 1.09098763e+00f}};
__constant float BB_B[7][4] = {
    {5.96945309e-11f, -4.85742887e-08f, -9.70622247e-05f, -4.07936148e-03f},
    {2.40430366e-11f, 5.55021075e-08f, -1.98503712e-04f, 2.89312858e-02f},
    {-1.40949732e-11f, 1.89878968e-07f, -3.56632824e-04f, 9.10767778e-02f},
    {-3.61460868e-11f, 2.84822009e-07f, -4.93211319e-04f, 1.56723440e-01f},
    {-1.97075738e-11f, 1.75359352e-07f, -2.50542825e-04f, -2.22783266e-02f},
    {-1.61997957e-13f, -1.64216008e-08f, 3.86216271e-04f, -7.38077418e-01f},
    {6.72650283e-13f, -2.73078809e-08f, 4.24098264e-04f, -7.52335691e-01f}};
__constant float BB_HOT[3] = {0.8262954810464208f, 0.9945080501520986f, 1.566307710274283f};
__constant float BB_COLD[3] = {5.413294490189271f, -0.20319390035873933f, -0.0822535242887164f};

VR_INLINE float bb_one(float t, int k)
{
    if (t >= 12000.0f) return BB_HOT[k];
    if (t < 800.0f) return BB_COLD[k];
    int i = 0;
    for (int b = 0; b < 6; ++b) i += t >= BB_BREAKS[b];
    if (k == 0) return BB_R[i][0] / t + BB_R[i][1] * t + BB_R[i][2];
    if (k == 1) return BB_G[i][0] / t + BB_G[i][1] * t + BB_G[i][2];
    return ((BB_B[i][0] * t + BB_B[i][1]) * t + BB_B[i][2]) * t + BB_B[i][3];
}

VR_INLINE vf m_blackbody(vf t, int k)
{
    uvf u;
    u.v = t;
#define BB_LANE(l) bb_one(u.a[l], k)
    return LANE_VECTOR(vf, BB_LANE);
#undef BB_LANE
}

/* ------------------------------------------------------- step 2: sampling every grid */

typedef struct { vf c[MATERIAL_CHANNELS]; } Sample;

/* The coefficients MATERIAL_EVAL writes: scattering, absorption and emission per unit length. */
typedef struct { vf sr, sg, sb, ar, ag, ab, er, eg, eb; } Coef;

VR_INLINE int m_int(float4 v, int k) { return k == 0 ? as_int(v.x) : k == 1 ? as_int(v.y) : k == 2 ? as_int(v.z) : as_int(v.w); }

/* The material's numbers in the volume's block M: after its header and its lights. */
VR_INLINE __global const float *m_numbers(__global const float4 *M)
{
    return (__global const float *)(M + MAT_HEADER + MAT_PER_LIGHT * m_int(M[0], 0));
}

/* Every channel's trilinear value at the lanes' points, from one cell: the layout's clamp and corner
 * addressing (the layout's sample_cell: dense.h's box, sparse.h's slot of floor(p)), then the same
 * eight corners of each channel, a channel stride apart. */
VR_INLINE Sample sample_channels(Grid *G, const Params *P, __global const float4 *M, vf x, vf y, vf z)
{
    int stride = m_int(M[P->lead.w], 2);
    Cell q = sample_cell(G, P, x, y, z);
    vi b = q.b, sx = q.sx, sy = q.sy, sz = q.sz;
    Sample s;
    for (int c = 0; c < MATERIAL_CHANNELS; ++c) {
        __global const VOXEL_T *v = G->vol + (size_t)c * (size_t)stride;
        s.c[c] = trilerp(gather(v, P, b), gather(v, P, b + sx), gather(v, P, b + sy), gather(v, P, b + sy + sx),
                         gather(v, P, b + sz), gather(v, P, b + sz + sx), gather(v, P, b + sz + sy),
                         gather(v, P, b + sz + sy + sx), &q);
    }
    return s;
}

/* The variants call sample_packet(G, P, x, y, z); under the material model it reads every channel.
 * The material table is reached through the kernel's own lut argument. */
#define sample_packet(G, P, x, y, z) sample_channels((G), (P), lut, (x), (y), (z))

/* ------------------------------------------------------- step 3a: classification */

/* A classified packet: scattering per unit length, the step's optical depth, the weight
 * (1 - exp(-tau)) / sigma_t of its radiance (dt where tau is 0), and the emission, per colour. */
typedef struct { vf sr, sg, sb, tr, tg, tb, qr, qg, qb, er, eg, eb; } Colour;

VR_INLINE Colour no_colour(void)
{
    Colour c = {F0, F0, F0, F0, F0, F0, F0, F0, F0, F0, F0, F0};
    return c;
}

VR_INLINE vf m_finite(vf v) { return v == v && fabs(v) < INFINITY ? v : F0; }

/* The weight of the step's radiance: (1 - exp(-tau)) / sigma_t = dt (1 - exp(-tau)) / tau, with its
 * limit dt where tau is below float's reach (its first terms: dt (1 - tau / 2)). */
VR_INLINE vf m_segment(vf tau, float dt)
{
    vf thin = dt * (1.0f - 0.5f * tau);
    if (!any_lane(MASK(tau > 1e-4f))) return thin;   /* the transparent samples: no expm1 to blend away */
    return tau > 1e-4f ? -expm1(-tau) * (dt / (tau > 1e-4f ? tau : (vf)(1.0f))) : thin;
}

VR_INLINE Colour classify_packet(__global const float4 *lut, const Params *P, Sample s)
{
    __global const float4 *M = lut + P->lead.w;
    Coef o = {F0, F0, F0, F0, F0, F0, F0, F0, F0};
    MATERIAL_EVAL(m_int(M[0], 3), m_numbers(M), &s, &o);
    float f = M[2].x, dt = P->origin.w;
    Colour c;
    /* a NaN grid value is transparent and dark, as in the transfer-function model */
    c.sr = m_finite(o.sr) * f; c.sg = m_finite(o.sg) * f; c.sb = m_finite(o.sb) * f;
    vf tr = c.sr + m_finite(o.ar) * f, tg = c.sg + m_finite(o.ag) * f, tb = c.sb + m_finite(o.ab) * f;
    c.tr = tr * dt; c.tg = tg * dt; c.tb = tb * dt;
    c.qr = m_segment(c.tr, dt); c.qg = m_segment(c.tg, dt); c.qb = m_segment(c.tb, dt);
    c.er = m_finite(o.er) * f; c.eg = m_finite(o.eg) * f; c.eb = m_finite(o.eb) * f;
    return c;
}

/* TVS's test per lane: extinction in some channel (the value test of TVS_TEST_VALUE has no meaning
 * for several grids, so the model's own test always applies). */
#define VISIBLE_P(s, c) (MASK((c).tr > 0.0f) | MASK((c).tg > 0.0f) | MASK((c).tb > 0.0f))

/* ------------------------------------------------------- step 3b: shading */

/* In-scattered radiance per unit length of every lane: r, g, b; a (unused). */
typedef struct { vf r, g, b, a; } Weight;

VR_INLINE Weight no_weight(void)
{
    Weight w = {F0, F0, F0, F0};
    return w;
}

VR_INLINE Weight keep_weight(Weight w, vi m)
{
    Weight k = {m ? w.r : F0, m ? w.g : F0, m ? w.b : F0, F0};
    return k;
}

/* A lighting volume of float4 records at the lanes' cells (lanes.h's point_cell of its points):
 * each lane's trilinear blend of its eight records, in float4 arithmetic, then as vectors. */
VR_INLINE void m_record4(__global const float4 *grid, const Cell *q, vf *x, vf *y, vf *z, vf *w)
{
    uvi base, ux, uy, uz;
    uvf wx, wy, wz;
    base.v = q->b; ux.v = q->sx; uy.v = q->sy; uz.v = q->sz; wx.v = q->wx; wy.v = q->wy; wz.v = q->wz;
    float4 out[LANES];
    for (int l = 0; l < LANES; ++l) {
        int i = base.a[l], ax = ux.a[l], ay = uy.a[l], az = uz.a[l];
        float a = wx.a[l], bb = wy.a[l], cc = wz.a[l];
        float4 c00 = mix(grid[i], grid[i + ax], a), c10 = mix(grid[i + ay], grid[i + ay + ax], a);
        float4 c01 = mix(grid[i + az], grid[i + az + ax], a), c11 = mix(grid[i + az + ay], grid[i + az + ay + ax], a);
        out[l] = mix(mix(c00, c10, bb), mix(c01, c11, bb), cc);
    }
#define REC_X(l) out[l].x
#define REC_Y(l) out[l].y
#define REC_Z(l) out[l].z
#define REC_W(l) out[l].w
    *x = LANE_VECTOR(vf, REC_X); *y = LANE_VECTOR(vf, REC_Y); *z = LANE_VECTOR(vf, REC_Z); *w = LANE_VECTOR(vf, REC_W);
#undef REC_X
#undef REC_Y
#undef REC_Z
#undef REC_W
}

#if LIGHT_COLOURS == 3
/* A volume's occlusion and glow in their shared records of two float4 (one index and weight per lane,
 * one 32-byte load and one float8 blend per corner). */
VR_INLINE void m_record8(__global const float4 *grid, const Cell *q, vf *ar, vf *ag, vf *ab, vf *er, vf *eg, vf *eb)
{
    uvi base, ux, uy, uz;
    uvf wx, wy, wz;
    base.v = q->b; ux.v = q->sx; uy.v = q->sy; uz.v = q->sz; wx.v = q->wx; wy.v = q->wy; wz.v = q->wz;
    __global const float *g = (__global const float *)grid;
    float8 out[LANES];
    for (int l = 0; l < LANES; ++l) {
        int i = base.a[l], ax = ux.a[l], ay = uy.a[l], az = uz.a[l];
        float a = wx.a[l], bb = wy.a[l], cc = wz.a[l];
        float8 c00 = mix(vload8(i, g), vload8(i + ax, g), a);
        float8 c10 = mix(vload8(i + ay, g), vload8(i + ay + ax, g), a);
        float8 c01 = mix(vload8(i + az, g), vload8(i + az + ax, g), a);
        float8 c11 = mix(vload8(i + az + ay, g), vload8(i + az + ay + ax, g), a);
        out[l] = mix(mix(c00, c10, bb), mix(c01, c11, bb), cc);
    }
#define PAIR_0(l) out[l].s0
#define PAIR_1(l) out[l].s1
#define PAIR_2(l) out[l].s2
#define PAIR_4(l) out[l].s4
#define PAIR_5(l) out[l].s5
#define PAIR_6(l) out[l].s6
    *ar = LANE_VECTOR(vf, PAIR_0); *ag = LANE_VECTOR(vf, PAIR_1); *ab = LANE_VECTOR(vf, PAIR_2);
    *er = LANE_VECTOR(vf, PAIR_4); *eg = LANE_VECTOR(vf, PAIR_5); *eb = LANE_VECTOR(vf, PAIR_6);
#undef PAIR_0
#undef PAIR_1
#undef PAIR_2
#undef PAIR_4
#undef PAIR_5
#undef PAIR_6
}
#endif

/* A shadow's or the world's transmittance per colour at the lanes' cells: optical depth read
 * trilinearly (it varies nearly linearly between the points, where the transmittance is exponential),
 * then exp; a grey volume (one float a point, gathered lane by lane as the grids' channels are) costs
 * a third of the reads and exps. */
VR_INLINE void m_through(__global const float *lit, int base, const Cell *q, vf *r, vf *g, vf *b)
{
#if LIGHT_COLOURS == 1
    __global const float *f = lit + base;
    uvi i0, i1, i2, i3, i4, i5, i6, i7;
    vi c = q->b, sx = q->sx, sy = q->sy, sz = q->sz;
    i0.v = c; i1.v = c + sx; i2.v = c + sy; i3.v = c + sy + sx;
    i4.v = c + sz; i5.v = c + sz + sx; i6.v = c + sz + sy; i7.v = c + sz + sy + sx;
#define LC_0(l) f[i0.a[l]]
#define LC_1(l) f[i1.a[l]]
#define LC_2(l) f[i2.a[l]]
#define LC_3(l) f[i3.a[l]]
#define LC_4(l) f[i4.a[l]]
#define LC_5(l) f[i5.a[l]]
#define LC_6(l) f[i6.a[l]]
#define LC_7(l) f[i7.a[l]]
    *r = exp(-trilerp(LANE_VECTOR(vf, LC_0), LANE_VECTOR(vf, LC_1), LANE_VECTOR(vf, LC_2), LANE_VECTOR(vf, LC_3),
                      LANE_VECTOR(vf, LC_4), LANE_VECTOR(vf, LC_5), LANE_VECTOR(vf, LC_6), LANE_VECTOR(vf, LC_7), q));
#undef LC_0
#undef LC_1
#undef LC_2
#undef LC_3
#undef LC_4
#undef LC_5
#undef LC_6
#undef LC_7
    *g = *r; *b = *r;
#else
    vf unused;
    m_record4((__global const float4 *)(lit + base), q, r, g, b, &unused);
    *r = exp(-*r); *g = exp(-*g); *b = exp(-*b);
#endif
}

/* Henyey-Greenstein per steradian (Cycles: |g| < 1e-3 is isotropic). */
VR_INLINE vf m_phase(vf cosine, float g)
{
    if (fabs(g) < 1e-3f) return (vf)(0.07957747154594767f);
    vf d = 1.0f + g * g - 2.0f * g * cosine;
    return (1.0f - g * g) * 0.07957747154594767f / (d * sqrt(d));
}

/* Single scattering at the lanes' points: every light's irradiance through its shadow volume, with
 * the phase of the angle between its way and the ray's, and the world's radiance through the ambient
 * volume (no phase: the ambient term of docs/model.md), times the scattering coefficient. */
VR_INLINE Weight shade_material(Grid *G, const Params *P, __global const float4 *lut, vf x, vf y, vf z, Colour c,
                                const Packet *k)
{
    __global const float4 *M = lut + P->lead.w;
    __global const float *lit = (__global const float *)G->grad;
    int lights = m_int(M[0], 0), ambient = m_int(M[0], 1);
    float4 world = M[1], frame = M[2], cells = M[4];
    float g = world.w, wpl2 = frame.y * frame.y;
    /* the point in the volume's local frame, and the ray's unit direction there (the headlight's opposite) */
    vf px = P->origin.x + x * P->spacing.x, py = P->origin.y + y * P->spacing.y, pz = P->origin.z + z * P->spacing.z;
    vf rx = -k->lx, ry = -k->ly, rz = -k->lz;
    vf lr = F0, lg = F0, lb = F0;
    for (int l = 0; l < lights; ++l) {
        __global const float4 *L = M + MAT_HEADER + l * MAT_PER_LIGHT;
        float4 at = L[0], power = L[1], axis = L[2], cone = L[3];
        int kind = (int)at.w;
        vf tx, ty, tz, scale;
        if (kind == 0) {   /* a sun: the same irradiance everywhere, from one direction */
            tx = (vf)(at.x); ty = (vf)(at.y); tz = (vf)(at.z);
            scale = (vf)(1.0f);
        } else {
            vf ox = at.x - px, oy = at.y - py, oz = at.z - pz;
            vf d2 = ox * ox + oy * oy + oz * oz;
            vf inv = rsqrt(d2 > 0.0f ? d2 : (vf)(1.0f));
            tx = ox * inv; ty = oy * inv; tz = oz * inv;
            scale = d2 > 0.0f ? 1.0f / (d2 * wpl2) : F0;   /* irradiance falls with the world distance squared */
            vf out = -(tx * axis.x + ty * axis.y + tz * axis.z);   /* the angle off the light's axis */
            if (kind == 2) {
                vf t = cone.x > 0.0f ? m_clamp01((out - axis.w) * cone.x) : m_step(out > axis.w);
                scale *= t * t * (3.0f - 2.0f * t);
            } else if (kind == 3) {
                scale *= vmax(out, F0);
            }
        }
        vf sr = (vf)(1.0f), sg = (vf)(1.0f), sb = (vf)(1.0f);
        int4 shadow = (int4)(as_int(L[4].x), as_int(L[4].y), as_int(L[4].z), as_int(L[4].w));
        if (shadow.x >= 0) {
            Cell q = point_cell(shadow.y, shadow.z, shadow.w, x * frame.z, y * frame.w, z * cells.x);
            m_through(lit, shadow.x, &q, &sr, &sg, &sb);
        }
        vf ph = m_phase(tx * rx + ty * ry + tz * rz, g) * scale;
        lr += power.x * sr * ph; lg += power.y * sg * ph; lb += power.z * sb * ph;
    }
    /* the world's occlusion and the volumes' glow: the same points, one cell for both */
    float4 dims = M[3];
    int glow = as_int(dims.w), shared = as_int(M[5].x);
    if (ambient >= 0 || glow >= 0) {
        Cell q = point_cell(as_int(dims.x), as_int(dims.y), as_int(dims.z), x * cells.y, y * cells.z, z * cells.w);
        vf ar = F0, ag = F0, ab = F0, er = F0, eg = F0, eb = F0, unused;
        if (shared) {   /* both, in one record a point */
#if LIGHT_COLOURS == 1
            m_record4((__global const float4 *)(lit + ambient), &q, &ar, &er, &eg, &eb);
            ar = exp(-ar); ag = ar; ab = ar;
#else
            m_record8((__global const float4 *)(lit + ambient), &q, &ar, &ag, &ab, &er, &eg, &eb);
            ar = exp(-ar); ag = exp(-ag); ab = exp(-ab);
#endif
        } else {
            if (ambient >= 0) m_through(lit, ambient, &q, &ar, &ag, &ab);
            if (glow >= 0) m_record4((__global const float4 *)(lit + glow), &q, &er, &eg, &eb, &unused);
        }
        /* the glow: the volumes' own light, scattered once (isotropically: its mean over directions) */
        lr += world.x * ar + er; lg += world.y * ag + eg; lb += world.z * ab + eb;
    }
    Weight w = {c.sr * lr, c.sg * lg, c.sb * lb, F0};
    return w;
}

#define shade_packet(G, P, x, y, z, c, k) shade_material((G), (P), lut, (x), (y), (z), (c), (k))

/* ------------------------------------------------------- step 4: compositing */

typedef struct { vf r, g, b, dr, dg, db, ar, ag, ab; } AccumP;   /* radiance, optical depth, transmittance */

VR_INLINE AccumP accum_packet(void)
{
    AccumP a = {F0, F0, F0, F0, F0, F0, (vf)(1.0f), (vf)(1.0f), (vf)(1.0f)};
    return a;
}

VR_INLINE void composite_packet(AccumP *a, Weight w, Colour c, vi m)
{
    a->r = m ? a->r + a->ar * (c.er + w.r) * c.qr : a->r;
    a->g = m ? a->g + a->ag * (c.eg + w.g) * c.qg : a->g;
    a->b = m ? a->b + a->ab * (c.eb + w.b) * c.qb : a->b;
    a->dr = m ? a->dr + c.tr : a->dr;
    a->dg = m ? a->dg + c.tg : a->dg;
    a->db = m ? a->db + c.tb : a->db;
    if (any_lane(m & (MASK(c.tr > 0.0f) | MASK(c.tg > 0.0f) | MASK(c.tb > 0.0f)))) {
        a->ar = exp(-a->dr); a->ag = exp(-a->dg); a->ab = exp(-a->db);
    }
}

/* ERT under the material model: every colour's optical depth past the stop. */
#define OPAQUE_P(acc, P) (MASK((acc).dr > (P)->misc.y) & MASK((acc).dg > (P)->misc.y) & MASK((acc).db > (P)->misc.y))

/* DELAY's sampling step (see lanes.h's): a held lane keeps its whole classified sample. */
VR_INLINE void sample_or_hold(Grid *G, const Params *P, __global const float4 *lut, vf x, vf y, vf z, vi go,
                              AccumP *acc, vi *i, vi *held, Colour *hc, vi *taken)
{
    Sample s = sample_packet(G, P, x, y, z);
    Colour c = classify_packet(lut, P, s);
    *taken += COUNT(go);
    vi lit = go & VISIBLE_P(s, c);
    vi dark = go & ~lit;
    composite_packet(acc, no_weight(), c, dark);
    *i = dark ? *i + 1 : *i;
#define HOLD(f) hc->f = lit ? c.f : hc->f
    HOLD(sr); HOLD(sg); HOLD(sb); HOLD(tr); HOLD(tg); HOLD(tb);
    HOLD(qr); HOLD(qg); HOLD(qb); HOLD(er); HOLD(eg); HOLD(eb);
#undef HOLD
    *held |= lit;
}

/* The radiance and 1 - the mean transmittance per pixel; the transmittance per colour in the second
 * half of out (the host puts the world behind it: chromatic absorption needs all three).  out holds
 * the rect's rows only (whole rows: an F12 band is a few of the frame's), the rect's first at row 0. */
VR_INLINE void write_packet(const Params *P, __global float4 *out, __global int4 *counters, int gx, int gy,
                            AccumP a, vi taken, vi shaded, vi skipped, vi stopped)
{
    uvf r, g, b, tr, tg, tb;
    uvi t, s, k, e;
    r.v = a.r; g.v = a.g; b.v = a.b; tr.v = a.ar; tg.v = a.ag; tb.v = a.ab;
    t.v = taken; s.v = shaded; k.v = skipped; e.v = stopped;
    int pixels = P->rect.y * P->image.x;
    for (int l = 0; l < LANES; ++l) {
        int x = gx + LANE_X(l), y = gy + LANE_Y(l);
        if (x >= P->rect.x || y >= P->rect.y) continue;
        int at = y * P->image.x + P->image.z + x;
        float mean = (tr.a[l] + tg.a[l] + tb.a[l]) * (1.0f / 3.0f);
        out[at] = (float4)(r.a[l], g.a[l], b.a[l], 1.0f - mean);
        out[pixels + at] = (float4)(tr.a[l], tg.a[l], tb.a[l], 0.0f);
        counters[y * P->rect.x + x] = (int4)(t.a[l], s.a[l], k.a[l], e.a[l]);
    }
}

#endif /* MATERIAL_H */
