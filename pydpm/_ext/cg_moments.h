/* Small dense kernels of the compiled runtime coarse-graining (pydpm/_ext/cg.pyx): outer-product
   accumulation of moment rows, written with restrict pointers and fixed trip counts so that the
   compiler vectorises them. */
#ifndef PYDPM_CG_MOMENTS_H
#define PYDPM_CG_MOMENTS_H

/* row[q * nv + m] += tp[q] * v[m], q < nq, m < nv */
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

/* the same for nv = 10 (density, momentum, momentum flux) and nq = 5 */
static inline void cg_outer_add10x5(double *__restrict row, const double *__restrict tp,
                                    const double *__restrict v)
{
    for (int q = 0; q < 5; q++) {
        const double p = tp[q];
        double *__restrict r = row + q * 10;
        for (int m = 0; m < 10; m++)
            r[m] += p * v[m];
    }
}

/* nv = 9 (contact sums) and nq = 6 */
static inline void cg_outer_add9x6(double *__restrict row, const double *__restrict tp,
                                   const double *__restrict v)
{
    for (int q = 0; q < 6; q++) {
        const double p = tp[q];
        double *__restrict r = row + q * 9;
        for (int m = 0; m < 9; m++)
            r[m] += p * v[m];
    }
}

/* bi -= T, bj += T (9 values; bi and bj are different rows) */
static inline void cg_pm9(double *__restrict bi, double *__restrict bj, const double *__restrict T)
{
    for (int m = 0; m < 9; m++) {
        bi[m] -= T[m];
        bj[m] += T[m];
    }
}
#endif
