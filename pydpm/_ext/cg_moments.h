/* Small dense kernels of the compiled runtime coarse-graining (pydpm/_ext/cg.pyx): outer-product
   accumulation of moment rows and the +- update of per-particle contact sums. Rows hold 10
   doubles per moment (9 contact values are padded with a zero); SSE2 (baseline on x86-64) packs
   two doubles per operation, other targets use the plain loops. */
#ifndef PYDPM_CG_MOMENTS_H
#define PYDPM_CG_MOMENTS_H

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

/* row[q * nv + m] += tp[q] * v[m], q < nq, m < nv (any nv) */
static inline void cg_outer_add(double *__restrict row, const double *__restrict tp, int nq,
                                const double *__restrict v, int nv)
{
    for (int q = 0; q < nq; q++) {
        const double p = tp[q];
        double *__restrict r = row + q * nv;
        for (int m = 0; m < nv; m++)
            r[m] += p * v[m];
    }
}

/* the same for nv = 10 */
static inline void cg_outer_add10(double *__restrict row, const double *__restrict tp, int nq,
                                  const double *__restrict v)
{
#if defined(__SSE2__)
    const __m128d v0 = _mm_loadu_pd(v), v1 = _mm_loadu_pd(v + 2), v2 = _mm_loadu_pd(v + 4);
    const __m128d v3 = _mm_loadu_pd(v + 6), v4 = _mm_loadu_pd(v + 8);
    for (int q = 0; q < nq; q++) {
        const __m128d p = _mm_set1_pd(tp[q]);
        double *r = row + 10 * q;
        _mm_storeu_pd(r, _mm_add_pd(_mm_loadu_pd(r), _mm_mul_pd(p, v0)));
        _mm_storeu_pd(r + 2, _mm_add_pd(_mm_loadu_pd(r + 2), _mm_mul_pd(p, v1)));
        _mm_storeu_pd(r + 4, _mm_add_pd(_mm_loadu_pd(r + 4), _mm_mul_pd(p, v2)));
        _mm_storeu_pd(r + 6, _mm_add_pd(_mm_loadu_pd(r + 6), _mm_mul_pd(p, v3)));
        _mm_storeu_pd(r + 8, _mm_add_pd(_mm_loadu_pd(r + 8), _mm_mul_pd(p, v4)));
    }
#else
    cg_outer_add(row, tp, nq, v, 10);
#endif
}

/* bi -= T, bj += T (10 values, the last one padding; bi and bj are different rows) */
static inline void cg_pm10(double *__restrict bi, double *__restrict bj, const double *__restrict T)
{
#if defined(__SSE2__)
    for (int m = 0; m < 10; m += 2) {
        const __m128d t = _mm_loadu_pd(T + m);
        _mm_storeu_pd(bi + m, _mm_sub_pd(_mm_loadu_pd(bi + m), t));
        _mm_storeu_pd(bj + m, _mm_add_pd(_mm_loadu_pd(bj + m), t));
    }
#else
    for (int m = 0; m < 10; m++) {
        bi[m] -= T[m];
        bj[m] += T[m];
    }
#endif
}
#endif
