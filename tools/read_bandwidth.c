/* How fast this machine reads memory: sums a 1 GiB array of doubles with OpenMP (best of
 * five), the threads set by OMP_NUM_THREADS. For the bandwidth estimates of
 * docs/performance.md ("What was tried", stop 26):
 *   gcc -O2 -fopenmp tools/read_bandwidth.c -o /tmp/read_bandwidth
 *   OMP_NUM_THREADS=1 /tmp/read_bandwidth; OMP_NUM_THREADS=2 /tmp/read_bandwidth */
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>

int main(void) {
  size_t n = (size_t)1 << 27;
  double *a = malloc(n * sizeof(double));
  if (!a) return 1;
#pragma omp parallel for
  for (size_t i = 0; i < n; i++) a[i] = i * 0.5;
  double best = 1e9, s = 0;
  for (int r = 0; r < 5; r++) {
    double t = omp_get_wtime();
#pragma omp parallel for reduction(+ : s)
    for (size_t i = 0; i < n; i++) s += a[i];
    t = omp_get_wtime() - t;
    if (t < best) best = t;
  }
  printf("threads %d: %.1f GB/s read (sum %g)\n", omp_get_max_threads(), n * 8 / best / 1e9, s);
  free(a);
  return 0;
}
