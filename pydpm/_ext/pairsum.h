/* The +- updates of per-particle contact sums: the engine's pass over its light records
   (engine.pyx Engine._forces, the CG hooks' pair sums: pydpm_psum_light) and the CG
   accumulator's own pair loop (cg.pyx cg_pair_sums, from light records: pydpm_psum_add).
   pydpm_psum_add: with a = f / r_z, T = a (x) r (9 values, T[3 i + j] = a_i r_j, and a zero
   pad), si -= T and bj += T on rows of 10 doubles. SSE2 (baseline on x86-64) packs two
   doubles per operation; other targets use plain loops. */
#ifndef PYDPM_PAIRSUM_H
#define PYDPM_PAIRSUM_H

#include <math.h>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

static inline void pydpm_psum_add(double *__restrict bj, double *__restrict si, double a0,
                                  double a1, double a2, double r0, double r1, double r2)
{
#if defined(__SSE2__)
    const __m128d t0 = _mm_mul_pd(_mm_set1_pd(a0), _mm_set_pd(r1, r0));
    const __m128d t1 = _mm_mul_pd(_mm_set_pd(a1, a0), _mm_set_pd(r0, r2));
    const __m128d t2 = _mm_mul_pd(_mm_set1_pd(a1), _mm_set_pd(r2, r1));
    const __m128d t3 = _mm_mul_pd(_mm_set1_pd(a2), _mm_set_pd(r1, r0));
    const __m128d t4 = _mm_mul_pd(_mm_set_pd(0.0, a2), _mm_set_pd(0.0, r2));
    _mm_storeu_pd(si, _mm_sub_pd(_mm_loadu_pd(si), t0));
    _mm_storeu_pd(si + 2, _mm_sub_pd(_mm_loadu_pd(si + 2), t1));
    _mm_storeu_pd(si + 4, _mm_sub_pd(_mm_loadu_pd(si + 4), t2));
    _mm_storeu_pd(si + 6, _mm_sub_pd(_mm_loadu_pd(si + 6), t3));
    _mm_storeu_pd(si + 8, _mm_sub_pd(_mm_loadu_pd(si + 8), t4));
    _mm_storeu_pd(bj, _mm_add_pd(_mm_loadu_pd(bj), t0));
    _mm_storeu_pd(bj + 2, _mm_add_pd(_mm_loadu_pd(bj + 2), t1));
    _mm_storeu_pd(bj + 4, _mm_add_pd(_mm_loadu_pd(bj + 4), t2));
    _mm_storeu_pd(bj + 6, _mm_add_pd(_mm_loadu_pd(bj + 6), t3));
    _mm_storeu_pd(bj + 8, _mm_add_pd(_mm_loadu_pd(bj + 8), t4));
#else
    const double t[9] = {a0 * r0, a0 * r1, a0 * r2, a1 * r0, a1 * r1, a1 * r2,
                         a2 * r0, a2 * r1, a2 * r2};
    for (int m = 0; m < 9; m++) {
        si[m] -= t[m];
        bj[m] += t[m];
    }
#endif
}

/* T = f (x) r (row-major 3x3, T[3 a + b] = f_a r_b): a contact's stress tensor */
static inline void pydpm_outer_fr(double *__restrict T, double f0, double f1, double f2,
                                  double r0, double r1, double r2)
{
    T[0] = f0 * r0; T[1] = f0 * r1; T[2] = f0 * r2;
    T[3] = f1 * r0; T[4] = f1 * r1; T[5] = f1 * r2;
    T[6] = f2 * r0; T[7] = f2 * r1; T[8] = f2 * r2;
}

/* row[0 .. w-1] += share; share = 0 */
static inline void pydpm_psum_flush(double *__restrict row, double *__restrict si, int w)
{
    for (int m = 0; m < w; m++) {
        row[m] += si[m];
        si[m] = 0.0;
    }
}

/* the fabric sums at 10 .. 16 (n (x) n: xx xy xz yy yz zz, and the contact count; 17 a zero
   pad) of both particles: n = r / |r| as the CG's record path forms it */
static inline void pydpm_psum_fabric(double *__restrict bi, double *__restrict bj, double r0,
                                     double r1, double r2)
{
    double inv = r0 * r0 + r1 * r1 + r2 * r2;
    inv = inv > 0.0 ? 1.0 / inv : 0.0;
#if defined(__SSE2__)
    const __m128d t0 = _mm_set_pd(r0 * r1 * inv, r0 * r0 * inv);
    const __m128d t1 = _mm_set_pd(r1 * r1 * inv, r0 * r2 * inv);
    const __m128d t2 = _mm_set_pd(r2 * r2 * inv, r1 * r2 * inv);
    const __m128d t3 = _mm_set_pd(0.0, 1.0);
    _mm_storeu_pd(bi + 10, _mm_add_pd(_mm_loadu_pd(bi + 10), t0));
    _mm_storeu_pd(bi + 12, _mm_add_pd(_mm_loadu_pd(bi + 12), t1));
    _mm_storeu_pd(bi + 14, _mm_add_pd(_mm_loadu_pd(bi + 14), t2));
    _mm_storeu_pd(bi + 16, _mm_add_pd(_mm_loadu_pd(bi + 16), t3));
    _mm_storeu_pd(bj + 10, _mm_add_pd(_mm_loadu_pd(bj + 10), t0));
    _mm_storeu_pd(bj + 12, _mm_add_pd(_mm_loadu_pd(bj + 12), t1));
    _mm_storeu_pd(bj + 14, _mm_add_pd(_mm_loadu_pd(bj + 14), t2));
    _mm_storeu_pd(bj + 16, _mm_add_pd(_mm_loadu_pd(bj + 16), t3));
#else
    const double t[7] = {r0 * r0 * inv, r0 * r1 * inv, r0 * r2 * inv, r1 * r1 * inv,
                         r1 * r2 * inv, r2 * r2 * inv, 1.0};
    for (int m = 0; m < 7; m++) {
        bi[10 + m] += t[m];
        bj[10 + m] += t[m];
    }
#endif
}

/* The engine's pair sums (engine.pyx Engine._forces; the rows of cg_hook.pxd CG_REC_PSUM),
   in a lean pass of their own after the pair loop. In the pair loop they cost about 10 % of a
   step more: that loop is bound by its dependency chains, and the extra live values and
   stores spill across it. The pass reads either the light records (pydpm_psum_light: the
   interacting candidates k = act[a], a < na, listed from the flags by pydpm_list_active, in
   list order; the force f = pfl[k] on i; the branch r = x_i - x_j + img[k] L formed here by
   the pair loop's own operations) or the fast pair loop's compact records (pydpm_psum_crec:
   one pydpm_crec per interacting candidate, written in list order, with the pair, f and the
   loop's own r: the same numbers, read in one stream). Each pair updates rows i and j of
   psum (width 10, or 18 with fabric) with six products: with u = r / r_dz, row i -= f (x) u
   and row j += f (x) u on the six columns T[3 a + b], b != dz (column dz, f_a itself: -+ the
   pair force, is not touched; the engine fills it from the pair forces after the loop), and
   pydpm_psum_fabric's sums. The pairs come sorted by i: i's share of the six is summed in
   registers while i repeats and taken off its row once (pydpm_share6_take), instead of a
   read-modify-write of the row per pair, each waiting for the last one's store. A pair with
   |r_dz| < tol is listed in pdir instead (11 doubles: x_i[dz], x_i[dz] - r_dz, f (x) r with
   the columns dz zero; its fabric sums still in the rows). perz (axis dz periodic): a pair
   whose image crosses the period along dz (img[dz] = s != 0) goes into the rows as any
   other, whose per-particle form puts its far end at x_j inside the period instead of at
   x_i - r (a whole period away); with the periodic antiderivative (Phi(u + L) = Phi(u) + 1)
   that misses s T uniformly on the axis, so s T (T = f (x) r / r_dz, its columns dz f
   itself; only those for a pair listed in pdir) is added to corr (9 doubles), which the hook
   adds to every point. split (a threaded engine's chunk): the rows outside [lo, hi) go into
   psum2 instead (no other chunk writes there), each listed once in tc (pydpm_touch).
   Both return nd plus the pairs listed. */

/* the passes in an x86-64-v4 (AVX-512) and a v3 (AVX2 + FMA) version beside the baseline,
   chosen at load time (GCC on x86-64): the same intrinsics VEX-encoded, with fused
   multiply-adds (about 15 % less time per pair than the SSE2 form on the CG benchmark scene) */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 11
#define PYDPM_PASS_CLONES \
    __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define PYDPM_PASS_CLONES
#endif

/* A compact record of an interacting candidate (64 bytes): the force on i, the branch vector
   r = x_i - x_j (+ the image shift) as the pair loop formed it, the pair, and the image
   index along the resolved axis (0 unless that axis is periodic) */
typedef struct {
    double f[3];
    double r[3];
    int i, j, cross, pad;
} pydpm_crec;

/* i's share of the six products, in registers: for dz = 0 or 2 the two columns of each a
   are adjacent (one SSE2 pair each), for dz = 1 six scalars */
typedef struct {
#if defined(__SSE2__)
    __m128d p0, p1, p2;
#endif
    double s[6];
} pydpm_share6;

static inline __attribute__((always_inline)) void pydpm_share6_zero(pydpm_share6 *h,
                                                                   const int dz)
{
#if defined(__SSE2__)
    if (dz != 1) {
        h->p0 = _mm_setzero_pd();
        h->p1 = h->p0;
        h->p2 = h->p0;
        return;
    }
#endif
    for (int m = 0; m < 6; m++)
        h->s[m] = 0.0;
}

/* share += t and row bj += t for the products t = f (x) (u0, u1) on the columns b0, b1 */
static inline __attribute__((always_inline)) void pydpm_share6_add(
    pydpm_share6 *h, double *__restrict bj, const int dz, double f0, double f1, double f2,
    double u0, double u1)
{
    const int b0 = dz == 0 ? 1 : 0, b1 = dz == 2 ? 1 : 2;
#if defined(__SSE2__)
    if (dz != 1) {
        const __m128d U = _mm_set_pd(u1, u0);
        const __m128d t0 = _mm_mul_pd(_mm_set1_pd(f0), U);
        const __m128d t1 = _mm_mul_pd(_mm_set1_pd(f1), U);
        const __m128d t2 = _mm_mul_pd(_mm_set1_pd(f2), U);
        h->p0 = _mm_add_pd(h->p0, t0);
        h->p1 = _mm_add_pd(h->p1, t1);
        h->p2 = _mm_add_pd(h->p2, t2);
        double *pj = bj + b0;
        _mm_storeu_pd(pj, _mm_add_pd(_mm_loadu_pd(pj), t0));
        _mm_storeu_pd(pj + 3, _mm_add_pd(_mm_loadu_pd(pj + 3), t1));
        _mm_storeu_pd(pj + 6, _mm_add_pd(_mm_loadu_pd(pj + 6), t2));
        return;
    }
#endif
    const double t[6] = {f0 * u0, f0 * u1, f1 * u0, f1 * u1, f2 * u0, f2 * u1};
    for (int a = 0; a < 3; a++) {
        h->s[2 * a] += t[2 * a];
        h->s[2 * a + 1] += t[2 * a + 1];
        bj[3 * a + b0] += t[2 * a];
        bj[3 * a + b1] += t[2 * a + 1];
    }
}

/* row b -= share */
static inline __attribute__((always_inline)) void pydpm_share6_take(double *__restrict b,
                                                                   const int dz,
                                                                   const pydpm_share6 *h)
{
    const int b0 = dz == 0 ? 1 : 0, b1 = dz == 2 ? 1 : 2;
#if defined(__SSE2__)
    if (dz != 1) {
        double *p = b + b0;
        _mm_storeu_pd(p, _mm_sub_pd(_mm_loadu_pd(p), h->p0));
        _mm_storeu_pd(p + 3, _mm_sub_pd(_mm_loadu_pd(p + 3), h->p1));
        _mm_storeu_pd(p + 6, _mm_sub_pd(_mm_loadu_pd(p + 6), h->p2));
        return;
    }
#endif
    for (int a = 0; a < 3; a++) {
        b[3 * a + b0] -= h->s[2 * a];
        b[3 * a + b1] -= h->s[2 * a + 1];
    }
}

/* The rows a chunk of a split pass wrote into psum2: mark[r] set and r in list[0 .. n-1]
   (the two chunks write disjoint rows, so they may share mark; the merge clears it) */
typedef struct {
    unsigned char *mark;
    int *list;
    long n;
} pydpm_touch;

/* the state of a pass: i's share, the row it belongs to, the rows outside the chunk */
typedef struct {
    pydpm_share6 h;
    long ci;
    pydpm_touch *tc;
    int nd;
} pydpm_pass;

/* row r of psum2 is written: list it once */
static inline __attribute__((always_inline)) void pydpm_pass_mark(pydpm_pass *s, const long r)
{
    pydpm_touch *t = s->tc;
    if (!t->mark[r]) {
        t->mark[r] = 1;
        t->list[t->n++] = (int)r;
    }
}

/* take the share off its row (into psum2 outside [lo, hi)) */
static inline __attribute__((always_inline)) void pydpm_pass_take(
    pydpm_pass *s, const int dz, const int pw, const int split, long lo, long hi,
    double *__restrict psum, double *__restrict psum2)
{
    const long ci = s->ci;
    if (ci < 0)
        return;
    const int fo = split && (ci < lo || ci >= hi);
    if (fo)
        pydpm_pass_mark(s, ci);
    pydpm_share6_take((fo ? psum2 : psum) + pw * ci, dz, &s->h);
}

/* one pair: force f on i, branch r, image index cross along dz (perz), x_i[dz] */
static inline __attribute__((always_inline)) void pydpm_pass_pair(
    pydpm_pass *s, const long i, const long j, const double f0, const double f1,
    const double f2, const double r0, const double r1, const double r2, const int cross,
    const double xiz, const int dz, const int fab, const double tol, double *__restrict psum,
    double *__restrict pdir, const int split, long lo, long hi, double *__restrict psum2,
    double *__restrict corr)
{
    const int pw = fab ? 18 : 10;
    if (i != s->ci) {
        pydpm_pass_take(s, dz, pw, split, lo, hi, psum, psum2);
        s->ci = i;
        pydpm_share6_zero(&s->h, dz);
    }
    double *bj = psum + pw * j;
    if (split && (j < lo || j >= hi)) {
        bj = psum2 + pw * j;
        pydpm_pass_mark(s, j);
    }
    if (fab) {
        double *bi = psum + pw * i;
        if (split && (i < lo || i >= hi)) {
            bi = psum2 + pw * i;
            pydpm_pass_mark(s, i);
        }
        pydpm_psum_fabric(bi, bj, r0, r1, r2);
    }
    const double rz = dz == 0 ? r0 : (dz == 1 ? r1 : r2);
    if (__builtin_expect(cross != 0, 0)) {
        const double sg = (double)cross, ff[3] = {f0, f1, f2}, rr[3] = {r0, r1, r2};
        const double q = fabs(rz) < tol ? 0.0 : sg / rz;
        for (int m = 0; m < 3; m++) {
            corr[3 * m + dz] += sg * ff[m];
            for (int b = 0; b < 3; b++)
                if (b != dz)
                    corr[3 * m + b] += ff[m] * rr[b] * q;
        }
    }
    if (__builtin_expect(fabs(rz) < tol, 0)) {
        double *b = pdir + 11 * s->nd++;
        b[0] = xiz;
        b[1] = b[0] - rz;
        pydpm_outer_fr(b + 2, f0, f1, f2, r0, r1, r2);
        for (int m = 0; m < 3; m++)
            b[2 + 3 * m + dz] = 0.0;
        return;
    }
    /* the six products f (x) u, u = r / r_dz on the columns b0, b1 */
    const double q = 1.0 / rz;
    const double u0 = (dz == 0 ? r1 : r0) * q, u1 = (dz == 2 ? r1 : r2) * q;
    pydpm_share6_add(&s->h, bj, dz, f0, f1, f2, u0, u1);
}

/* a pass's state at its start (no share yet; the rows outside the chunk listed in tc) */
static inline __attribute__((always_inline)) pydpm_pass pydpm_pass_start(const int dz, int nd,
                                                                         pydpm_touch *tc)
{
    pydpm_pass s;
    s.ci = -1;
    s.tc = tc;
    s.nd = nd;
    pydpm_share6_zero(&s.h, dz);
    return s;
}

/* the last share off its row; returns nd */
static inline __attribute__((always_inline)) int pydpm_pass_finish(
    pydpm_pass *s, const int dz, const int fab, const int split, long lo, long hi,
    double *__restrict psum, double *__restrict psum2)
{
    pydpm_pass_take(s, dz, fab ? 18 : 10, split, lo, hi, psum, psum2);
    return s->nd;
}

static inline __attribute__((always_inline)) int pydpm_psum_light_dz(
    long na, const int *__restrict act, const int *__restrict pi, const int *__restrict pj,
    const double *__restrict pfl, const double *__restrict x,
    const signed char *__restrict img, int anyper, double L0, double L1, double L2,
    const int dz, const int fab, double tol, double *__restrict psum, double *__restrict pdir,
    int nd, const int split, long lo, long hi, double *__restrict psum2, pydpm_touch *tc, int perz,
    double *__restrict corr, int lef, int leg, double les)
{
    pydpm_pass s = pydpm_pass_start(dz, nd, tc);
    for (long a = 0; a < na; a++) {
        const long k = act[a], i = pi[k], j = pj[k];
        const double *xi = x + 3 * i, *xj = x + 3 * j, *f = pfl + 3 * k;
        double r0 = xi[0] - xj[0], r1 = xi[1] - xj[1], r2 = xi[2] - xj[2];
        int cross = 0;
        if (anyper) {
            const signed char *g = img + 3 * k;
            if (g[0] | g[1] | g[2]) {
                r0 += g[0] * L0;
                r1 += g[1] * L1;
                r2 += g[2] * L2;
                if (lef >= 0 && g[leg]) {
                    /* Lees-Edwards: the image across the sheared face is shifted along the
                       flow (lef != dz: the engine reads light records for a flow axis) */
                    const double sh = g[leg] * les;
                    if (lef == 0)
                        r0 += sh;
                    else if (lef == 1)
                        r1 += sh;
                    else
                        r2 += sh;
                }
                cross = perz ? g[dz] : 0;
            } else {
                /* no image: what adding the zero shifts gives (a -0.0 becomes +0.0) */
                r0 = r0 + 0.0;
                r1 = r1 + 0.0;
                r2 = r2 + 0.0;
            }
        }
        pydpm_pass_pair(&s, i, j, f[0], f[1], f[2], r0, r1, r2, cross, xi[dz], dz, fab, tol,
                        psum, pdir, split, lo, hi, psum2, corr);
    }
    return pydpm_pass_finish(&s, dz, fab, split, lo, hi, psum, psum2);
}

/* the same over compact records: nseg segments, rec + s0[g] .. + s0[g] + sn[g], in order */
static inline __attribute__((always_inline)) int pydpm_psum_crec_dz(
    int nseg, const long *s0, const long *sn, const pydpm_crec *__restrict rec,
    const double *__restrict x, const int dz, const int fab, double tol,
    double *__restrict psum, double *__restrict pdir, int nd, const int split, long lo,
    long hi, double *__restrict psum2, pydpm_touch *tc, double *__restrict corr)
{
    pydpm_pass s = pydpm_pass_start(dz, nd, tc);
    for (int g = 0; g < nseg; g++) {
        const pydpm_crec *e = rec + s0[g], *end = e + sn[g];
        for (; e < end; e++) {
            const long i = e->i;
            pydpm_pass_pair(&s, i, e->j, e->f[0], e->f[1], e->f[2], e->r[0], e->r[1], e->r[2],
                            e->cross, x[3 * i + dz], dz, fab, tol, psum, pdir, split, lo, hi,
                            psum2, corr);
        }
    }
    return pydpm_pass_finish(&s, dz, fab, split, lo, hi, psum, psum2);
}

/* The candidates k < P with pact[k] set, in order, into alist; returns their number (without
   branches: the flags follow no pattern a predictor could learn) */
static inline long pydpm_list_active(long P, const unsigned char *__restrict pact,
                                     int *__restrict alist)
{
    long na = 0;
    for (long k = 0; k < P; k++) {
        alist[na] = (int)k;
        na += pact[k] != 0;
    }
    return na;
}

/* The copy of a pass for the constants dz, fab and split: CALL(DZ, FAB, S) */
#define PYDPM_PASS_DZ(CALL, FAB, S) \
    (dz == 2 ? CALL(2, FAB, S) : (dz == 0 ? CALL(0, FAB, S) : CALL(1, FAB, S)))
#define PYDPM_PASS_COPY(CALL)                                                    \
    (split ? (fab ? PYDPM_PASS_DZ(CALL, 1, 1) : PYDPM_PASS_DZ(CALL, 0, 1))        \
           : (fab ? PYDPM_PASS_DZ(CALL, 1, 0) : PYDPM_PASS_DZ(CALL, 0, 0)))

/* One chunk of the threaded engines' pass (Engine._psum_pass_split, split): the same sums,
   with the rows outside [lo, hi) into psum2 (listed in tc); without split the serial pass
   (pydpm_psum_light; tc unused). The axis, the fabric flag and
   split are constants in each copy of pydpm_psum_light_dz. */
PYDPM_PASS_CLONES
static int pydpm_psum_light_split(long na, const int *act, const int *pi, const int *pj,
                                  const double *pfl, const double *x, const signed char *img,
                                  int anyper, double L0, double L1, double L2, int dz, int fab,
                                  double tol, double *psum, double *pdir, int nd, int split,
                                  long lo, long hi, double *psum2, pydpm_touch *tc, int perz,
                                  double *corr, int lef, int leg, double les)
{
#define PYDPM_PSL(DZ, FAB, S) pydpm_psum_light_dz(na, act, pi, pj, pfl, x, img, anyper, L0, L1, \
                                                  L2, DZ, FAB, tol, psum, pdir, nd, S, lo, hi, \
                                                  psum2, tc, perz, corr, lef, leg, les)
    return PYDPM_PASS_COPY(PYDPM_PSL);
#undef PYDPM_PSL
}

/* The serial pass: pydpm_psum_light_split without the split */
static int pydpm_psum_light(long na, const int *act, const int *pi, const int *pj,
                            const double *pfl, const double *x, const signed char *img,
                            int anyper, double L0, double L1, double L2, int dz, int fab,
                            double tol, double *psum, double *pdir, int nd, int perz,
                            double *corr, int lef, int leg, double les)
{
    return pydpm_psum_light_split(na, act, pi, pj, pfl, x, img, anyper, L0, L1, L2, dz, fab, tol,
                                  psum, pdir, nd, 0, 0, 0, psum, NULL, perz, corr, lef, leg, les);
}

/* The pass over compact records (split as in pydpm_psum_light_split; serial: split 0) */
PYDPM_PASS_CLONES
static int pydpm_psum_crec(int nseg, const long *s0, const long *sn, const void *rec,
                           const double *x, int dz, int fab, double tol, double *psum,
                           double *pdir, int nd, int split, long lo, long hi, double *psum2,
                           pydpm_touch *tc, double *corr)
{
    const pydpm_crec *r = (const pydpm_crec *)rec;
#define PYDPM_PSC(DZ, FAB, S) pydpm_psum_crec_dz(nseg, s0, sn, r, x, DZ, FAB, tol, psum, pdir, \
                                                 nd, S, lo, hi, psum2, tc, corr)
    return PYDPM_PASS_COPY(PYDPM_PSC);
#undef PYDPM_PSC
}

#endif
