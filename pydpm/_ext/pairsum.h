/* The +- update of per-particle contact sums shared by the engine's fast pair loop
   (engine.pyx psum_pair, the CG hooks' pair sums) and the CG accumulator's own pair loop
   (cg.pyx cg_pair_sums, from light records): with a = f / r_z, T = a (x) r (9 values,
   T[3 i + j] = a_i r_j, and a zero pad), si -= T and bj += T on rows of 10 doubles. SSE2
   (baseline on x86-64) packs two doubles per operation; other targets use plain loops. */
#ifndef PYDPM_PAIRSUM_H
#define PYDPM_PAIRSUM_H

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

#endif
