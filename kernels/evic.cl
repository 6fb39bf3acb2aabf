/* EVIC (thesis Figure 3) in two passes over the voxels in C storage order (x fastest).
 *
 *   evic_sums   pass 1: per work-group sum, finite count, min and max of the (clipped) values
 *   evic_pairs  pass 2: per work-group count of pairs (i-1, i) whose difference exceeds `cut`
 *
 * Both write one partial per work-group; the host adds them exactly (Python integers, or fsum for
 * doubles), so no float32 accumulation and no atomics anywhere.
 *
 * Built per storage type with:
 *   VOXEL       storage scalar (uchar, char, ushort, short, uint, int, ulong, long, float, double)
 *   VOXEL_MIN/MAX  its range (OpenCL's UCHAR_MAX etc.), the identities of min and max
 *   FLOAT_PATH  0: exact integer arithmetic; 1: IEEE double, with non-finite voxels excluded
 *   DIFF        integer path: type of a difference (short for 8-bit, int for 16-bit, long beyond)
 *   LANE        integer path: type of one vector lane's running sum (ushort/short for 8-bit, int
 *               for 16-bit, long beyond)
 *   SPLIT_SUM   integer path, 64-bit storage: sum v >> 31 and v & 0x7fffffff separately (exact)
 *   RUN         voxels per work-item, a multiple of 16
 *   WG          work-group size, a power of two (the reduction tree halves it)
 *
 * Layout: each work-item walks RUN contiguous voxels with 16-wide vector loads.  On a CPU device
 * (PoCL) a work-group is a loop over its work-items on one core, so contiguous runs make each
 * core stream through memory and let LLVM map the 16-lane types onto SSE/AVX registers; a GPU
 * would rather interleave work-items for coalescing (the host picks a short RUN there).
 * The work is branch-free per voxel: a voxel's content never changes the instruction stream.
 */

#if FLOAT_PATH
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define VOXEL16 CAT(VOXEL, 16)

#if RUN % 16 != 0
#error "RUN must be a multiple of 16"
#endif

/* PoCL's CPU kernel library compiles its builtins (vload16, min, clamp, convert_*, isfinite,
 * select, fmin...) as out-of-line calls, and its uchar vload16 assembles the vector from 2-byte
 * loads: in the hot loops every builtin would be a call that spills the vector registers.  So the
 * loops use only operators, which LLVM maps straight onto SIMD instructions:
 *   loads: a 16-lane vector type aligned to one element, so LLVM emits unaligned loads (vmovdqu)
 *          at any voxel index (pass 2 reads at i - 1);
 *   conversions: clang's __builtin_convertvector (sign/zero extension or int-to-double);
 *   min/max/clamp/select: the ternary operator, which is lane-wise on vectors. */
typedef VOXEL16 __attribute__((aligned(sizeof(VOXEL)))) voxel16_u;
#define LOAD16(p) (*(__global const voxel16_u *)(p))
#define CONV16(x, T) __builtin_convertvector((x), CAT(T, 16))
/* Software prefetch one page (4 KiB) ahead.  A run is 4 KiB of uchar voxels and the CPU's L2
 * stream prefetcher stops at 4 KiB page boundaries, so without this every work-item's run starts
 * with demand misses; measured on PoCL (2 cores), each pass went from about 60% of a plain read
 * loop's bandwidth to all of it.  Prefetches never fault, so reading past the buffer is harmless;
 * GPU targets drop the hint. */
#define PREFETCH(p) __builtin_prefetch((p) + 4096 / sizeof(VOXEL))
#define MIN(a, b) ((a) < (b) ? (a) : (b))
#define MAX(a, b) ((a) > (b) ? (a) : (b))
#define CLAMP(x, lo, hi) MIN(MAX((x), (lo)), (hi))

/* Horizontal reductions of a 16-lane vector, once per work-item. */
#define HSUM16(x) (HSUM4((x).s0123 + (x).s4567 + (x).s89ab + (x).scdef))
#define HSUM4(w) ((w).s0 + (w).s1 + (w).s2 + (w).s3)
#define HMIN16(x) (HMIN4(MIN(MIN((x).s0123, (x).s4567), MIN((x).s89ab, (x).scdef))))
#define HMIN4(w) (MIN(MIN((w).s0, (w).s1), MIN((w).s2, (w).s3)))
#define HMAX16(x) (HMAX4(MAX(MAX((x).s0123, (x).s4567), MAX((x).s89ab, (x).scdef))))
#define HMAX4(w) (MAX(MAX((w).s0, (w).s1), MAX((w).s2, (w).s3)))

/* Work-group tree reduction; every work-item gets the total.  The leading barrier lets one local
 * buffer serve several reductions in a row (work-item 0 may still be reading the last total).
 * Local memory and log2(WG) barriers instead of atomics: exact for long and deterministic for
 * double, whatever the order in which the hardware schedules work-items. */
#define DEFINE_REDUCE(NAME, TYPE, OP)                                       \
    static TYPE NAME(__local TYPE *buf, TYPE x)                             \
    {                                                                       \
        const uint lid = get_local_id(0);                                   \
        barrier(CLK_LOCAL_MEM_FENCE);                                       \
        buf[lid] = x;                                                       \
        barrier(CLK_LOCAL_MEM_FENCE);                                       \
        for (uint s = WG / 2; s > 0; s >>= 1) {                             \
            if (lid < s) buf[lid] = OP(buf[lid], buf[lid + s]);             \
            barrier(CLK_LOCAL_MEM_FENCE);                                   \
        }                                                                   \
        return buf[0];                                                      \
    }
#define ADD(a, b) ((a) + (b))

DEFINE_REDUCE(reduce_add_long, long, ADD)

/* The run of this work-item, clipped to [lo, n). */
#define RUN_BOUNDS(lo, n)                                               \
    const ulong start_ = (ulong)get_global_id(0) * RUN;                 \
    const ulong s = MAX(start_, (ulong)(lo));                           \
    const ulong e = MIN(start_ + RUN, (ulong)(n));

#if !FLOAT_PATH
/* ------------------------------------------------------------------ exact integer path */

#define DIFF16 CAT(DIFF, 16)
#define LANE16 CAT(LANE, 16)

DEFINE_REDUCE(reduce_min_voxel, VOXEL, MIN)
DEFINE_REDUCE(reduce_max_voxel, VOXEL, MAX)

/* Pass 1 over one run: sum of the (clipped) values and their raw min/max.  Values are clipped in
 * the storage type (the host clamps the window to it), so the 16-lane min/max/clamp stay as
 * narrow as the data: 16 uchar lanes are one SSE register.  A LANE sum cannot overflow: RUN <= 4096
 * gives a lane at most 256 values, 256 * 255 < 2^16 (ushort lanes for uchar, one vpmovzxbw and
 * one vpaddw per 16 voxels), 256 * 65535 < 2^31 (int lanes), 256 * 2^32 < 2^63 (long lanes);
 * 64-bit storage is split into two sums.  Inlined with a constant `clip` so the unclipped copy
 * carries no clamp. */
static inline __attribute__((always_inline))
void run_sums(__global const VOXEL *restrict v, const ulong s, const ulong e, const VOXEL clo,
              const VOXEL chi, const int clip, long *sum, long *sum_lo, VOXEL *lo, VOXEL *hi)
{
    const VOXEL16 clo16 = (VOXEL16)(clo), chi16 = (VOXEL16)(chi);
    LANE16 acc = 0, acc_lo = 0;
    VOXEL16 lo16 = (VOXEL16)(VOXEL_MAX), hi16 = (VOXEL16)(VOXEL_MIN);
    ulong i = s;
    for (; i + 16 <= e; i += 16) {
        PREFETCH(v + i);
        const VOXEL16 x = LOAD16(v + i);
        lo16 = MIN(lo16, x);
        hi16 = MAX(hi16, x);
        const LANE16 w = CONV16(clip ? CLAMP(x, clo16, chi16) : x, LANE);
#if SPLIT_SUM
        acc += w >> 31;
        acc_lo += w & 0x7fffffff;
#else
        acc += w;
#endif
    }
    for (; i < e; ++i) {
        const VOXEL x = v[i];
        *lo = MIN(*lo, x);
        *hi = MAX(*hi, x);
        const long w = (long)(clip ? CLAMP(x, clo, chi) : x);
#if SPLIT_SUM
        *sum += w >> 31;
        *sum_lo += w & 0x7fffffff;
#else
        *sum += w;
#endif
    }
    *sum += HSUM16(CONV16(acc, long));  /* widen first: the lanes' total may not fit a lane */
    *sum_lo += HSUM16(CONV16(acc_lo, long));
    *lo = MIN(*lo, HMIN16(lo16));
    *hi = MAX(*hi, HMAX16(hi16));
}

__kernel __attribute__((reqd_work_group_size(WG, 1, 1)))
void evic_sums(__global const VOXEL *restrict v, const ulong first, const ulong n,
               const VOXEL clo, const VOXEL chi, const int clip,
               __global long *out_sum, __global long *out_sum_lo,
               __global VOXEL *out_min, __global VOXEL *out_max)
{
    __local long lsum[WG];
    __local VOXEL lext[WG];
    RUN_BOUNDS(first, n)
    long sum = 0, sum_lo = 0;
    VOXEL lo = VOXEL_MAX, hi = VOXEL_MIN;
    if (s < e) {
        if (clip) run_sums(v, s, e, clo, chi, 1, &sum, &sum_lo, &lo, &hi);
        else run_sums(v, s, e, clo, chi, 0, &sum, &sum_lo, &lo, &hi);
    }
    const long gsum = reduce_add_long(lsum, sum);
    const long gsum_lo = reduce_add_long(lsum, sum_lo);
    const VOXEL glo = reduce_min_voxel(lext, lo);
    const VOXEL ghi = reduce_max_voxel(lext, hi);
    if (get_local_id(0) == 0) {
        const size_t g = get_group_id(0);
        out_sum[g] = gsum;
        out_sum_lo[g] = gsum_lo;
        out_min[g] = glo;
        out_max[g] = ghi;
    }
}

/* One pair as the vector lanes compute it (the scalar tail and row fix-ups must agree exactly). */
static inline long pair_changes(__global const VOXEL *restrict v, const ulong i, const VOXEL clo,
                                const VOXEL chi, const DIFF cut, const int absolute)
{
    /* Clamping with the full storage range (no window) is a no-op, so the scalar path always clamps. */
    DIFF d = (DIFF)CLAMP(v[i], clo, chi) - (DIFF)CLAMP(v[i - 1], clo, chi);
    if (absolute) d = MAX(d, (DIFF)-d);
    return d > cut;
}

/* The vector loop, inlined four times with constant `absolute` and `clip`, so each copy is
 * branch-free and the unclipped ones carry no clamp.
 * A comparison of vectors yields -1 per true lane, hence `acc -=`; each lane counts at most
 * RUN / 16 = 256 pairs, so even short lanes cannot overflow. */
static inline __attribute__((always_inline))
long run_changes(__global const VOXEL *restrict v, const ulong s, const ulong e, const VOXEL clo,
                 const VOXEL chi, const DIFF cut, const int absolute, const int clip)
{
    const VOXEL16 clo16 = (VOXEL16)(clo), chi16 = (VOXEL16)(chi);
    const DIFF16 cut16 = (DIFF16)(cut);
    DIFF16 acc = 0;
    long changes = 0;
    ulong i = s;
    for (; i + 16 <= e; i += 16) {
        PREFETCH(v + i);
        /* Two overlapping unaligned loads of the same cache lines: the second is an L1 hit. */
        const VOXEL16 x = LOAD16(v + i - 1), y = LOAD16(v + i);
        const DIFF16 a = CONV16(clip ? CLAMP(x, clo16, chi16) : x, DIFF);
        const DIFF16 b = CONV16(clip ? CLAMP(y, clo16, chi16) : y, DIFF);
        DIFF16 d = b - a;
        if (absolute) d = MAX(d, -d);
        acc -= d > cut16;
    }
    for (; i < e; ++i) changes += pair_changes(v, i, clo, chi, cut, absolute);
    return changes + HSUM16(CONV16(acc, long));
}

/* Pass 2.  `v` starts at global voxel `base`; pairs (i-1, i) for local i >= 1 (a chunk after the
 * first carries the previous chunk's last voxel at local 0).  Pairs that start an x-row, global
 * index a multiple of nx, are counted by the vector loop and taken out again when !wrap: one
 * scalar fix-up per row keeps the hot loop free of row tests. */
__kernel __attribute__((reqd_work_group_size(WG, 1, 1)))
void evic_pairs(__global const VOXEL *restrict v, const ulong n, const ulong base, const ulong nx,
                const VOXEL clo, const VOXEL chi, const int clip, const DIFF cut,
                const int absolute, const int wrap, __global long *out_changes,
                __global long *out_valid)
{
    __local long lsum[WG];
    RUN_BOUNDS(1, n)
    long changes = 0;
    if (s < e) {
        if (absolute)
            changes = clip ? run_changes(v, s, e, clo, chi, cut, 1, 1)
                           : run_changes(v, s, e, clo, chi, cut, 1, 0);
        else
            changes = clip ? run_changes(v, s, e, clo, chi, cut, 0, 1)
                           : run_changes(v, s, e, clo, chi, cut, 0, 0);
        if (!wrap) {
            for (ulong g = (base + s + nx - 1) / nx * nx; g < base + e; g += nx)
                changes -= pair_changes(v, g - base, clo, chi, cut, absolute);
        }
    }
    const long total = reduce_add_long(lsum, changes);
    if (get_local_id(0) == 0) {
        out_changes[get_group_id(0)] = total;
        out_valid[get_group_id(0)] = 0;  /* integer voxels are always finite */
    }
}

#else
/* ------------------------------------------------------------------ float64 path */

/* Finite: exponent bits not all ones (NaN and +-Inf have them all set).  A bit test, so it needs
 * no builtin and no fast-math assumption. */
#define EXP_MASK 0x7ff0000000000000L
#define FINITE16(x) ((as_long16(x) & EXP_MASK) != EXP_MASK)
#define FINITE(x) ((as_long(x) & EXP_MASK) != EXP_MASK)

DEFINE_REDUCE(reduce_add_double, double, ADD)
DEFINE_REDUCE(reduce_min_double, double, MIN)
DEFINE_REDUCE(reduce_max_double, double, MAX)

/* Pass 1: sum of (clip(v) - offset) over finite voxels, their count and their raw min/max.
 * The finite mask is taken before clipping (a clip could turn a NaN into a bound).  Doubles:
 * float32 voxels convert exactly and 2^27 of them near 1e38 still sum far below DBL_MAX. */
__kernel __attribute__((reqd_work_group_size(WG, 1, 1)))
void evic_sums(__global const VOXEL *restrict v, const ulong first, const ulong n,
               const double offset, const double clo, const double chi,
               __global double *out_sum, __global long *out_count,
               __global double *out_min, __global double *out_max)
{
    __local double ld[WG];
    __local long ll[WG];
    RUN_BOUNDS(first, n)
    const double16 clo16 = (double16)(clo), chi16 = (double16)(chi), off16 = (double16)(offset);
    const double16 zero16 = (double16)(0.0), inf16 = (double16)(INFINITY);
    double16 acc = zero16, lo16 = inf16, hi16 = -inf16;
    long16 cnt = 0;
    double sum = 0.0, lo = INFINITY, hi = -INFINITY;
    long count = 0;
    ulong i = s;
    for (; i + 16 <= e; i += 16) {
        PREFETCH(v + i);
        const double16 x = CONV16(LOAD16(v + i), double);
        const long16 ok = FINITE16(x);
        lo16 = ok ? MIN(lo16, x) : lo16;
        hi16 = ok ? MAX(hi16, x) : hi16;
        acc += ok ? CLAMP(x, clo16, chi16) - off16 : zero16;
        cnt -= ok;
    }
    for (; i < e; ++i) {
        const double x = (double)v[i];
        if (FINITE(x)) {
            lo = MIN(lo, x);
            hi = MAX(hi, x);
            sum += CLAMP(x, clo, chi) - offset;
            count += 1;
        }
    }
    sum += HSUM16(acc);
    count += HSUM16(cnt);
    lo = MIN(lo, HMIN16(lo16));
    hi = MAX(hi, HMAX16(hi16));

    const double gsum = reduce_add_double(ld, sum);
    const long gcount = reduce_add_long(ll, count);
    const double glo = reduce_min_double(ld, lo);
    const double ghi = reduce_max_double(ld, hi);
    if (get_local_id(0) == 0) {
        const size_t g = get_group_id(0);
        out_sum[g] = gsum;
        out_count[g] = gcount;
        out_min[g] = glo;
        out_max[g] = ghi;
    }
}

/* One pair, as the lanes compute it: a change in bit 0, "both finite" in bit 1. */
static inline long pair_bits(__global const VOXEL *restrict v, const ulong i, const double offset,
                             const double clo, const double chi, const double cut, const int absolute)
{
    const double a = (double)v[i - 1], b = (double)v[i];
    if (!(FINITE(a) && FINITE(b))) return 0;
    double d = (CLAMP(b, clo, chi) - offset) - (CLAMP(a, clo, chi) - offset);
    if (absolute) d = d < 0.0 ? -d : d;
    return 2 | (d > cut);
}

/* The same operations in the same order as numpy (convert, clip, subtract the offset, subtract),
 * so every difference is bit-identical to the reference; only the threshold's sum order differs. */
static inline __attribute__((always_inline))
long2 run_pairs(__global const VOXEL *restrict v, const ulong s, const ulong e, const double offset,
                const double clo, const double chi, const double cut, const int absolute)
{
    const double16 clo16 = (double16)(clo), chi16 = (double16)(chi), off16 = (double16)(offset);
    const double16 cut16 = (double16)(cut);
    long16 acc = 0, valid = 0;
    long2 out = 0;
    ulong i = s;
    for (; i + 16 <= e; i += 16) {
        PREFETCH(v + i);
        const double16 a = CONV16(LOAD16(v + i - 1), double);
        const double16 b = CONV16(LOAD16(v + i), double);
        const long16 ok = FINITE16(a) & FINITE16(b);
        double16 d = (CLAMP(b, clo16, chi16) - off16) - (CLAMP(a, clo16, chi16) - off16);
        if (absolute) d = d < 0.0 ? -d : d;
        acc -= ok & (d > cut16);
        valid -= ok;
    }
    for (; i < e; ++i) {
        const long bits = pair_bits(v, i, offset, clo, chi, cut, absolute);
        out.x += bits & 1;
        out.y += bits >> 1;
    }
    out.x += HSUM16(acc);
    out.y += HSUM16(valid);
    return out;
}

__kernel __attribute__((reqd_work_group_size(WG, 1, 1)))
void evic_pairs(__global const VOXEL *restrict v, const ulong n, const ulong base, const ulong nx,
                const double offset, const double clo, const double chi, const double cut,
                const int absolute, const int wrap, __global long *out_changes,
                __global long *out_valid)
{
    __local long ll[WG];
    RUN_BOUNDS(1, n)
    long2 counts = 0;
    if (s < e) {
        counts = absolute ? run_pairs(v, s, e, offset, clo, chi, cut, 1)
                          : run_pairs(v, s, e, offset, clo, chi, cut, 0);
        if (!wrap) {
            for (ulong g = (base + s + nx - 1) / nx * nx; g < base + e; g += nx) {
                const long bits = pair_bits(v, g - base, offset, clo, chi, cut, absolute);
                counts.x -= bits & 1;
                counts.y -= bits >> 1;
            }
        }
    }
    const long changes = reduce_add_long(ll, counts.x);
    const long valid = reduce_add_long(ll, counts.y);
    if (get_local_id(0) == 0) {
        out_changes[get_group_id(0)] = changes;
        out_valid[get_group_id(0)] = valid;
    }
}

#endif
