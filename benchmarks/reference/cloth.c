/* The C -O3 reference of the cloth benchmark: the same damped-spring law, gravity, nails and
 * symplectic Euler as pbmsim, written the way a C programmer would (one loop over springs that
 * scatters both ends at once, then one loop over particles). Built and called by
 * benchmarks/performance.py through ctypes on pbmsim's own arrays, so both run the same scene. */
#include <math.h>
#include <stddef.h>

void symplectic_euler_steps(long n, long m, double *x, double *v, double *f,
                            const double *weight, const double *inv_mass, const unsigned char *fixed,
                            const long *a, const long *b, const double *ks, const double *kd,
                            const double *rest, double h, long steps)
{
    for (long step = 0; step < steps; ++step) {
        for (long i = 0; i < 3 * n; ++i) f[i] = weight[i];
        for (long s = 0; s < m; ++s) {
            const long i = 3 * a[s], j = 3 * b[s];
            const double dx = x[i] - x[j], dy = x[i + 1] - x[j + 1], dz = x[i + 2] - x[j + 2];
            const double dvx = v[i] - v[j], dvy = v[i + 1] - v[j + 1], dvz = v[i + 2] - v[j + 2];
            const double l = sqrt(dx * dx + dy * dy + dz * dz);
            if (l <= 1e-12) continue;
            const double inv = 1.0 / l;
            const double mag = (ks[s] * (l - rest[s]) + kd[s] * (dvx * dx + dvy * dy + dvz * dz) * inv) * inv;
            f[i] -= mag * dx; f[i + 1] -= mag * dy; f[i + 2] -= mag * dz;
            f[j] += mag * dx; f[j + 1] += mag * dy; f[j + 2] += mag * dz;
        }
        for (long p = 0; p < n; ++p) {
            if (fixed[p]) continue;
            for (int c = 0; c < 3; ++c) {
                v[3 * p + c] += h * f[3 * p + c] * inv_mass[p];
                x[3 * p + c] += h * v[3 * p + c];
            }
        }
    }
}
