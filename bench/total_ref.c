/* Plain C reference of localization.triangulation.total_batch, for bench_localization.py only.
 *
 * ToTal (Pierlot & Van Droogenbroeck, "A New Three Object Triangulation Algorithm for Mobile
 * Robot Positioning", IEEE T-RO 30(3), 2014), in the same homogeneous form as the Python module
 * (steps 1-7 of its final algorithm, T31 kept as num/den, cyclic permutation of a nearly
 * degenerate pair, the |1/D|·L² reliability test): the same arithmetic row by row, so that the
 * bench compares numpy against a compiled loop doing identical work. Written for this project;
 * not the authors' library. Built at bench time: gcc -O2 -shared -fPIC total_ref.c -lm.
 */
#define _GNU_SOURCE /* sincos, M_PI */
#include <math.h>
#include <stddef.h>

#define PERMUTE_SIN 1e-3

/* Wrap to (-pi, pi] the way the module does: pi - ((pi - a) mod 2pi), mod with a floor. */
static double wrap(double a)
{
    const double two_pi = 2.0 * M_PI;
    double r = fmod(M_PI - a, two_pi);
    if (r < 0.0)
        r += two_pi;
    return M_PI - r;
}

/* beacons: (n, 3, 2) row-major, or (3, 2) when shared != 0; angles: (n, 3) row-major.
 * Outputs (n,) each; invalid rows get NaN and valid[i] = 0. */
void total_batch_c(const double *beacons, int shared, const double *angles, long n,
                   double max_scaled_inv_d, double *xo, double *yo, double *to, double *io,
                   unsigned char *valid)
{
    for (long i = 0; i < n; ++i) {
        const double *b = shared ? beacons : beacons + 6 * i;
        const double *a = angles + 3 * i;
        double x1 = b[0], y1 = b[1], x2 = b[2], y2 = b[3], x3 = b[4], y3 = b[5];
        double a1 = a[0], a2 = a[1], a3 = a[2];
        const double bx1 = x1, by1 = y1, al1 = a1; /* heading from the caller's B1 (step 7) */
        double s12, c12, s23, c23;
        sincos(a2 - a1, &s12, &c12);
        sincos(a3 - a2, &s23, &c23);
        if (fabs(s12) < PERMUTE_SIN || fabs(s23) < PERMUTE_SIN) {
            /* rotate (1, 2, 3) so that the pair with the smallest |sin| becomes (3, 1) */
            double s31 = sin(a1 - a3);
            double m[3] = {fabs(s12), fabs(s23), fabs(s31)};
            int k = 0;
            if (m[1] < m[k]) k = 1;
            if (m[2] < m[k]) k = 2;
            double px[3] = {x1, x2, x3}, py[3] = {y1, y2, y3}, pa[3] = {a1, a2, a3};
            int i1 = (k + 1) % 3, i2 = (k + 2) % 3, i3 = k;
            x1 = px[i1]; y1 = py[i1]; a1 = pa[i1];
            x2 = px[i2]; y2 = py[i2]; a2 = pa[i2];
            x3 = px[i3]; y3 = py[i3]; a3 = pa[i3];
            sincos(a2 - a1, &s12, &c12);
            sincos(a3 - a2, &s23, &c23);
        }
        /* step 1: B2 at the origin */
        double x1p = x1 - x2, y1p = y1 - y2, x3p = x3 - x2, y3p = y3 - y2;
        /* step 2: cotangents, T31 = num/den */
        double t12 = c12 / s12, t23 = c23 / s23;
        double num = 1.0 - t12 * t23, den = t12 + t23;
        /* step 3: circle centres ((3,1) times den) */
        double x12 = x1p + t12 * y1p, y12 = y1p - t12 * x1p;
        double x23 = x3p - t23 * y3p, y23 = y3p + t23 * x3p;
        double x31 = den * (x3p + x1p) + num * (y3p - y1p);
        double y31 = den * (y3p + y1p) - num * (x3p - x1p);
        /* step 4: k'31 (times den) */
        double k31 = den * (x1p * x3p + y1p * y3p) + num * (x1p * y3p - x3p * y1p);
        /* step 5: D (times den) */
        double dy12 = y12 - y23, dx12 = x23 - x12;
        double dh = dy12 * (x31 - den * x23) + dx12 * (y31 - den * y23);
        double scale2 = x1p * x1p + y1p * y1p + x3p * x3p + y3p * y3p;
        /* step 6, 7 */
        double f = k31 / dh;
        double xr = x2 + f * dy12, yr = y2 + f * dx12;
        double th = wrap(atan2(by1 - yr, bx1 - xr) - al1);
        int ok = dh != 0.0 && fabs(den) * scale2 <= max_scaled_inv_d * fabs(dh)
                 && isfinite(xr) && isfinite(yr) && isfinite(th);
        if (ok) {
            xo[i] = xr; yo[i] = yr; to[i] = th; io[i] = den / dh;
        } else {
            xo[i] = yo[i] = to[i] = io[i] = NAN;
        }
        valid[i] = (unsigned char)ok;
    }
}
