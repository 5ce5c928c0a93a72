/* Cost of a four-lane AVX2 gather of doubles against four scalar loads put into a vector,
 * from an array that stays in L1 (4096 triples of doubles, random triple indices), three
 * independent accumulators so that neither loop waits on its additions.
 *   gcc -O2 -mavx2 tools/gather_cost.c -o /tmp/gather_cost && /tmp/gather_cost
 * (docs/performance.md, "What was tried", stop 17) */
#include <immintrin.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(void) {
    const int n = 4096, m = 1 << 16;
    const long rounds = 400;
    double *a = aligned_alloc(64, sizeof(double) * 3 * n);
    int *idx = aligned_alloc(64, sizeof(int) * m);
    for (int i = 0; i < 3 * n; i++) a[i] = 0.5 * i;
    srand(1);
    for (int i = 0; i < m; i++) idx[i] = 3 * (rand() % n);
    __m256d g0 = _mm256_setzero_pd(), g1 = g0, g2 = g0;
    double t0 = seconds();
    for (long r = 0; r < rounds; r++)
        for (int i = 0; i < m; i += 4) {
            __m128i v = _mm_load_si128((const __m128i *)(idx + i));
            g0 = _mm256_add_pd(g0, _mm256_i32gather_pd(a, v, 8));
            g1 = _mm256_add_pd(g1, _mm256_i32gather_pd(a + 1, v, 8));
            g2 = _mm256_add_pd(g2, _mm256_i32gather_pd(a + 2, v, 8));
        }
    double t1 = seconds();
    __m256d s0 = _mm256_setzero_pd(), s1 = s0, s2 = s0;
    for (long r = 0; r < rounds; r++)
        for (int i = 0; i < m; i += 4) {
            const int *p = idx + i;
            s0 = _mm256_add_pd(s0, _mm256_setr_pd(a[p[0]], a[p[1]], a[p[2]], a[p[3]]));
            s1 = _mm256_add_pd(s1, _mm256_setr_pd(a[p[0] + 1], a[p[1] + 1], a[p[2] + 1], a[p[3] + 1]));
            s2 = _mm256_add_pd(s2, _mm256_setr_pd(a[p[0] + 2], a[p[1] + 2], a[p[2] + 2], a[p[3] + 2]));
        }
    double t2 = seconds();
    double o[4], q[4];
    _mm256_storeu_pd(o, _mm256_add_pd(g0, _mm256_add_pd(g1, g2)));
    _mm256_storeu_pd(q, _mm256_add_pd(s0, _mm256_add_pd(s1, s2)));
    double count = (double)rounds * (m / 4) * 3;
    printf("four-lane gather: %.2f ns; four scalar loads into a vector: %.2f ns (sums %g %g)\n",
           1e9 * (t1 - t0) / count, 1e9 * (t2 - t1) / count, o[0], q[0]);
    return o[0] == q[0] ? 0 : 1;
}
