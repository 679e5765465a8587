/* The plate's setup in C; see plate_setup.h. The numpy code it follows is the reference the
 * tests compare the standalone FMUs with. */
#include "plate_setup.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "plate_kernel.h"

/* ---- linear algebra the setup needs (small, dense, symmetric) ------------------------------ */

/* Eigenvalues (ascending) and eigenvectors (columns of v, unit length) of the symmetric n x n
 * a (destroyed), by cyclic Jacobi rotations: accurate to rounding for any symmetric matrix. */
static void symmetric_eigen(int n, double *a, double *v, double *w) {
    for (int i = 0; i < n * n; i++) v[i] = 0.0;
    for (int i = 0; i < n; i++) v[i * n + i] = 1.0;
    for (int sweep = 0; sweep < 100; sweep++) {
        double off = 0.0, total = 0.0;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                total += a[i * n + j] * a[i * n + j];
                if (i != j) off += a[i * n + j] * a[i * n + j];
            }
        if (off <= 1e-32 * total || off == 0.0) break;
        for (int p = 0; p < n; p++)
            for (int q = p + 1; q < n; q++) {
                double apq = a[p * n + q];
                if (apq == 0.0) continue;
                double theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < n; k++) { /* columns p, q */
                    double akp = a[k * n + p], akq = a[k * n + q];
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for (int k = 0; k < n; k++) { /* rows p, q */
                    double apk = a[p * n + k], aqk = a[q * n + k];
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for (int k = 0; k < n; k++) {
                    double vkp = v[k * n + p], vkq = v[k * n + q];
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
    }
    for (int i = 0; i < n; i++) w[i] = a[i * n + i];
    for (int i = 0; i < n; i++) { /* ascending, as LAPACK's */
        int best = i;
        for (int j = i + 1; j < n; j++)
            if (w[j] < w[best]) best = j;
        if (best == i) continue;
        double t = w[i];
        w[i] = w[best];
        w[best] = t;
        for (int k = 0; k < n; k++) {
            t = v[k * n + i];
            v[k * n + i] = v[k * n + best];
            v[k * n + best] = t;
        }
    }
}

/* The spectral norm of the n x n matrix g: sqrt of the largest eigenvalue of g^T g. */
static double spectral_norm(int n, const double *g) {
    double *gtg = (double *)calloc((size_t)n * n, sizeof(double));
    double *v = (double *)malloc((size_t)n * n * sizeof(double));
    double *w = (double *)malloc((size_t)n * sizeof(double));
    double norm = NAN;
    if (gtg && v && w) {
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double sum = 0.0;
                for (int k = 0; k < n; k++) sum += g[k * n + i] * g[k * n + j];
                gtg[i * n + j] = sum;
            }
        symmetric_eigen(n, gtg, v, w);
        norm = sqrt(fmax(w[n - 1], 0.0));
    }
    free(gtg);
    free(v);
    free(w);
    return norm;
}

/* ---- the parameters --------------------------------------------------------------------- */


/* As Python's repr of a float (the messages read as params.py's). */
const char *plate_number(double value, char out[40]) {
    for (int digits = 1; digits <= 17; digits++) {
        snprintf(out, 40, "%.*g", digits, value);
        if (strtod(out, NULL) == value) break;
    }
    if (!strpbrk(out, ".eEn")) strcat(out, ".0");
    return out;
}

static int inside(const char *xname, double x, const char *yname, double y, const Params *p,
                  char *why, size_t size) {
    char t[40], u[40];
    if (!(0.0 <= x && x <= p->a)) {
        snprintf(why, size, "parameter '%s' must be within the plate, 0 <= %s <= a = %s (got "
                 "%s)", xname, xname, plate_number(p->a, t), plate_number(x, u));
        return -1;
    }
    if (!(0.0 <= y && y <= p->b)) {
        snprintf(why, size, "parameter '%s' must be within the plate, 0 <= %s <= b = %s (got "
                 "%s)", yname, yname, plate_number(p->b, t), plate_number(y, u));
        return -1;
    }
    return 0;
}

/* params.py's validate: the rules among several parameters (each alone is within its
 * declaration, which the face has checked). */
int plate_validate(const Params *p, char *why, size_t size) {
    char t[40], u[40];
    double thin = fmin(p->a, p->b) / 10;
    if (p->h >= thin) {
        snprintf(why, size, "parameter 'h' must be < min(a, b)/10 = %g m for thin-plate theory "
                 "(got %s)", thin, plate_number(p->h, t));
        return -1;
    }
    for (int i = 0; i < N; i++)
        if (fabs(p->q0[i]) > Q0_OVER_H * p->h) {
            snprintf(why, size, "parameter 'q0' must be within +-%g plate thicknesses, |q0| <= "
                     "%g m (von Karman theory) (got %s for q0[%d])", Q0_OVER_H, Q0_OVER_H * p->h,
                     plate_number(p->q0[i], t), i + 1);
            return -1;
        }
    if (inside("load_x", p->load_x, "load_y", p->load_y, p, why, size) ||
        inside("probe_x", p->probe_x, "probe_y", p->probe_y, p, why, size))
        return -1;
    if (p->patch_a > p->a) {
        snprintf(why, size, "parameter 'patch_a' must be <= a = %g m (the patch must fit on the "
                 "plate) (got %s)", p->a, plate_number(p->patch_a, t));
        return -1;
    }
    if (p->patch_b > p->b) {
        snprintf(why, size, "parameter 'patch_b' must be <= b = %g m (the patch must fit on the "
                 "plate) (got %s)", p->b, plate_number(p->patch_b, t));
        return -1;
    }
    double ha = p->patch_a / 2, hb = p->patch_b / 2;
    for (int k = 0; k < P; k++) {
        double x = p->patch_x[k], y = p->patch_y[k];
        if (!(ha <= x && x <= p->a - ha)) {
            snprintf(why, size, "parameter 'patch_x[%d]' must be in [%g, %g] so the patch lies "
                     "on the plate (got %s)", k + 1, ha, p->a - ha, plate_number(x, t));
            return -1;
        }
        if (!(hb <= y && y <= p->b - hb)) {
            snprintf(why, size, "parameter 'patch_y[%d]' must be in [%g, %g] so the patch lies "
                     "on the plate (got %s)", k + 1, hb, p->b - hb, plate_number(y, t));
            return -1;
        }
    }
    for (int k = 0; k < P; k++)
        for (int j = 0; j < k; j++)
            if (fabs(p->patch_x[k] - p->patch_x[j]) < p->patch_a * (1 - 1e-9) &&
                fabs(p->patch_y[k] - p->patch_y[j]) < p->patch_b * (1 - 1e-9)) {
                snprintf(why, size, "parameter 'patch_x[%d]' must be at least patch_a = %g m "
                         "(in x) or patch_b = %g m (in y) away from patch %d (patches must not "
                         "overlap) (got %s)", k + 1, p->patch_a, p->patch_b, j + 1,
                         plate_number(p->patch_x[k], u));
                return -1;
            }
    return 0;
}

/* ---- the structure: modes, laminate modes, membrane, piezo matrices ------------------------ */

double plate_alpha(int i, const Params *p) { return PLATE_MODE_M[i] * M_PI / p->a; }
double plate_beta(int i, const Params *p) { return PLATE_MODE_N[i] * M_PI / p->b; }

/* q_sine-indexed rows as plate-mode rows of an n-mode basis: out (n x cols) = basis^T in. */
static void to_modes(int n, const double *basis, const double *in, int cols, double *out) {
    if (!basis) {
        memcpy(out, in, sizeof(double) * (size_t)n * cols);
        return;
    }
    for (int i = 0; i < n; i++)
        for (int c = 0; c < cols; c++) {
            double sum = 0.0;
            for (int k = 0; k < n; k++) sum += basis[k * n + i] * in[k * cols + c];
            out[i * cols + c] = sum;
        }
}

void plate_to_modes(const PlateStructure *m, const double *in, int cols, double *out) {
    to_modes(N, m->basis, in, cols, out);
}

/* piezo._interval_products: int_lo^hi sin(k_i s) sin(k_j s) ds (ss) and cos cos (cc). */
static double cos_integral(double w, double lo, double hi) {
    return w > 0.0 ? (sin(w * hi) - sin(w * lo)) / w : hi - lo;
}

/* model.laminate_modes for the n modes (mode_m, mode_n): their frequencies (omega, the bare
 * plate's on entry) and the basis (n x n, allocated) of the plate with laminate patches. */
static int laminate_modes(int n, const int *mode_m, const int *mode_n, double *omega,
                          const double *mass, double **basis_out, const Params *p, char *why,
                          size_t size) {
    size_t nn = (size_t)n * n;
    /* sx cx sy cy dm dk ss cc l inv t a unit vectors weight, then al be w; order */
    double *heap = (double *)calloc(15 * nn + 3 * (size_t)n, sizeof(double));
    int *order = (int *)malloc(sizeof(int) * (size_t)n);
    double *basis = (double *)malloc(sizeof(double) * nn);
    if (!heap || !order || !basis) {
        free(heap);
        free(order);
        free(basis);
        snprintf(why, size, "out of memory");
        return -1;
    }
    double *sx = heap, *cx = sx + nn, *sy = cx + nn, *cy = sy + nn, *dm = cy + nn,
           *dk = dm + nn, *ss = dk + nn, *cc = ss + nn, *l = cc + nn, *inv = l + nn,
           *t = inv + nn, *a = t + nn, *unit = a + nn, *vectors = unit + nn,
           *weight = vectors + nn, *al = weight + nn, *be = al + n, *w = be + n;
    for (int i = 0; i < n; i++) {
        al[i] = mode_m[i] * M_PI / p->a;
        be[i] = mode_n[i] * M_PI / p->b;
    }
    for (int k = 0; k < P; k++) {
        double x1 = p->patch_x[k] - p->patch_a / 2, x2 = p->patch_x[k] + p->patch_a / 2;
        double y1 = p->patch_y[k] - p->patch_b / 2, y2 = p->patch_y[k] + p->patch_b / 2;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double mx = cos_integral(fabs(al[i] - al[j]), x1, x2);
                double px = cos_integral(al[i] + al[j], x1, x2);
                double my = cos_integral(fabs(be[i] - be[j]), y1, y2);
                double py = cos_integral(be[i] + be[j], y1, y2);
                sx[i * n + j] = 0.5 * (mx - px);
                cx[i * n + j] = 0.5 * (mx + px);
                sy[i * n + j] = 0.5 * (my - py);
                cy[i * n + j] = 0.5 * (my + py);
            }
        for (size_t e = 0; e < nn; e++) {
            ss[e] += sx[e] * sy[e];
            cc[e] += cx[e] * cy[e];
        }
    }
    double half = p->h / 2.0;
    double layer = p->E_p * (pow(half + p->patch_h, 3) - pow(half, 3)) /
                   (3.0 * (1.0 - pow(p->nu_p, 2)));
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double a2i = al[i] * al[i], a2j = al[j] * al[j], b2i = be[i] * be[i],
                   b2j = be[j] * be[j];
            double curvature = a2i * a2j + b2i * b2j + p->nu_p * (a2i * b2j + b2i * a2j);
            double twist = 2.0 * (1.0 - p->nu_p) * ((al[i] * be[i]) * (al[j] * be[j]));
            dm[i * n + j] = 2.0 * p->rho_p * p->patch_h * ss[i * n + j];
            dk[i * n + j] = 2.0 * layer * (curvature * ss[i * n + j] + twist * cc[i * n + j]);
        }
    int status = -1;
    /* M + dM = L L^T, then the symmetric (L^-1)(K + dK)(L^-T) */
    for (int j = 0; j < n; j++) {
        double d = mass[j] + dm[j * n + j];
        for (int k = 0; k < j; k++) d -= l[j * n + k] * l[j * n + k];
        if (!(d > 0.0)) {
            snprintf(why, size, "the laminate plate's mass matrix is not positive definite");
            goto done;
        }
        l[j * n + j] = sqrt(d);
        for (int i = j + 1; i < n; i++) {
            double s = dm[i * n + j];
            for (int k = 0; k < j; k++) s -= l[i * n + k] * l[j * n + k];
            l[i * n + j] = s / l[j * n + j];
        }
    }
    for (int j = 0; j < n; j++) { /* inv = L^-1, lower triangular */
        inv[j * n + j] = 1.0 / l[j * n + j];
        for (int i = j + 1; i < n; i++) {
            double s = 0.0;
            for (int k = j; k < i; k++) s -= l[i * n + k] * inv[k * n + j];
            inv[i * n + j] = s / l[i * n + i];
        }
    }
    for (int i = 0; i < n; i++) /* t = inv (K + dK) */
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++) {
                double kk = dk[k * n + j] + (k == j ? mass[k] * (omega[k] * omega[k]) : 0);
                s += inv[i * n + k] * kk;
            }
            t[i * n + j] = s;
        }
    for (int i = 0; i < n; i++) /* a = t inv^T */
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++) s += t[i * n + k] * inv[j * n + k];
            a[i * n + j] = s;
        }
    for (int i = 0; i < n; i++) /* exactly symmetric, as eigh reads one triangle */
        for (int j = 0; j < i; j++) a[j * n + i] = a[i * n + j];
    symmetric_eigen(n, a, unit, w);
    for (int i = 0; i < n; i++) /* vectors = inv^T unit */
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++) s += inv[k * n + i] * unit[k * n + j];
            vectors[i * n + j] = s;
            weight[i * n + j] = fabs(s);
        }
    for (int round = 0; round < n; round++) { /* the largest remaining component pairs them */
        size_t best = 0;
        for (size_t e = 1; e < nn; e++)
            if (weight[e] > weight[best]) best = e;
        int sine = (int)(best / n), plate = (int)(best % n);
        order[sine] = plate;
        for (int k = 0; k < n; k++) {
            weight[sine * n + k] = -1.0;
            weight[k * n + plate] = -1.0;
        }
    }
    for (int j = 0; j < n; j++) {
        double scale = sqrt(mass[j]);
        for (int i = 0; i < n; i++) basis[i * n + j] = vectors[i * n + order[j]] * scale;
    }
    for (int j = 0; j < n; j++) {
        double d = basis[j * n + j];
        double sign = d > 0 ? 1.0 : d < 0 ? -1.0 : 0.0;
        for (int i = 0; i < n; i++) basis[i * n + j] *= sign;
        omega[j] = sqrt(w[order[j]]);
    }
    *basis_out = basis;
    basis = NULL;
    status = 0;
done:
    free(heap);
    free(order);
    free(basis);
    return status;
}

/* membrane.Membrane: the matrices G_s (term by term, in the order of sorted (p, r), then the
 * two uniform stresses), as G'_s = G_s sqrt(4/m) kept pair by pair for the kernel, and
 * kappa = 12 sum_s ||G_s||^2 / m (times ||basis||^4). */
static int membrane(PlateStructure *m, const Params *p, char *why, size_t size) {
    int max_m = 0, max_n = 0;
    for (int i = 0; i < N; i++) {
        if (PLATE_MODE_M[i] > max_m) max_m = PLATE_MODE_M[i];
        if (PLATE_MODE_N[i] > max_n) max_n = PLATE_MODE_N[i];
    }
    int np = 2 * max_m + 1, nr = 2 * max_n + 1, nn = N * N;
    double *rhs = (double *)calloc((size_t)np * nr * nn, sizeof(double));
    double *g = (double *)calloc((size_t)(np * nr + 2) * nn, sizeof(double));
    if (!rhs || !g) {
        free(rhs);
        free(g);
        snprintf(why, size, "out of memory");
        return -1;
    }
    double unit = pow(M_PI, 2) / (p->a * p->b);
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) {
            int mi = PLATE_MODE_M[i], ni = PLATE_MODE_N[i], mj = PLATE_MODE_M[j],
                nj = PLATE_MODE_N[j];
            double minus = -0.5 * pow((mi * nj - mj * ni) * unit, 2);
            double plus = 0.5 * pow((mi * nj + mj * ni) * unit, 2);
            int px[2] = {abs(mi - mj), mi + mj}, ry[2] = {abs(ni - nj), ni + nj};
            rhs[((size_t)px[0] * nr + ry[0]) * nn + i * N + j] += 0.25 * minus;
            rhs[((size_t)px[0] * nr + ry[1]) * nn + i * N + j] += 0.25 * plus;
            rhs[((size_t)px[1] * nr + ry[0]) * nn + i * N + j] += 0.25 * plus;
            rhs[((size_t)px[1] * nr + ry[1]) * nn + i * N + j] += 0.25 * minus;
        }
    int s = 0;
    for (int pp = 0; pp < np; pp++)
        for (int r = 0; r < nr; r++) {
            if (pp == 0 && r == 0) continue; /* identically zero */
            const double *mat = rhs + ((size_t)pp * nr + r) * nn;
            int any = 0;
            for (int e = 0; e < nn; e++) any |= mat[e] != 0.0;
            if (!any) continue;
            double k2 = pow(pp * M_PI / p->a, 2) + pow(r * M_PI / p->b, 2);
            double eps = (pp ? 0.5 : 1.0) * (r ? 0.5 : 1.0);
            double root = sqrt(0.5 * p->h * p->E * p->a * p->b * eps / pow(k2, 2));
            for (int e = 0; e < nn; e++) g[(size_t)s * nn + e] = root * mat[e];
            s++;
        }
    free(rhs);
    if (p->inplane == 1) {
        double k0 = p->h * p->a * p->b * p->E / (2.0 * (1.0 - pow(p->nu, 2)));
        double r1 = sqrt(k0 * (1 + p->nu) / 2), r2 = sqrt(k0 * (1 - p->nu) / 2);
        for (int i = 0; i < N; i++) {
            double sx = pow(plate_alpha(i, p), 2) / 8.0, sy = pow(plate_beta(i, p), 2) / 8.0;
            g[(size_t)s * nn + i * N + i] = r1 * (sx + sy);
            g[(size_t)(s + 1) * nn + i * N + i] = r2 * (sx - sy);
        }
        s += 2;
    }
    m->n_terms = s;
    double bound = 0.0;
    for (int k = 0; k < s; k++) bound += pow(spectral_norm(N, g + (size_t)k * nn), 2);
    double mass_min = m->mass[0];
    for (int i = 1; i < N; i++) mass_min = fmin(mass_min, m->mass[i]);
    m->kappa = 12.0 * bound / mass_min;
    if (m->basis) m->kappa *= pow(spectral_norm(N, m->basis), 4);
    /* G' pair by pair (plate_kernel.h): the non-zero terms of each pair i <= j, in order */
    int pairs = N * (N + 1) / 2;
    m->pair_term = (int *)malloc(sizeof(int) * SK_PAIR_SLOTS * pairs);
    m->pair_val = (double *)calloc((size_t)SK_PAIR_SLOTS * pairs, sizeof(double));
    if (!m->pair_term || !m->pair_val) {
        free(g);
        snprintf(why, size, "out of memory");
        return -1;
    }
    double scale = sqrt(4.0 / m->mass[0]);
    int pair = 0;
    for (int i = 0; i < N; i++)
        for (int j = i; j < N; j++, pair++) {
            int slot = 0;
            for (int k = 0; k < SK_PAIR_SLOTS; k++) m->pair_term[SK_PAIR_SLOTS * pair + k] = s;
            for (int k = 0; k < s; k++) {
                double value = g[(size_t)k * nn + i * N + j] * scale;
                if (value == 0.0) continue;
                if (slot == SK_PAIR_SLOTS) {
                    free(g);
                    snprintf(why, size, "the modes give a pair of modes more than the %d stress "
                             "terms the kernel provides", SK_PAIR_SLOTS);
                    return -1;
                }
                m->pair_term[SK_PAIR_SLOTS * pair + slot] = k;
                m->pair_val[SK_PAIR_SLOTS * pair + slot] = value;
                slot++;
            }
        }
    free(g);
    return 0;
}

/* piezo.actuator_matrix and sensor_matrix of the n modes (mode_m, mode_n) in the plate's
 * modes (basis, or NULL): actuator (n x P, N per V), sensor (P x n, V per m); 0, or -1 out of
 * memory. */
static int piezo(int n, const int *mode_m, const int *mode_n, const double *basis,
                 const Params *p, double *actuator, double *sensor) {
    double lambda = p->E_p * p->d31 * (p->h + p->patch_h) / (2.0 * (1.0 - p->nu_p));
    double capacitance = p->eps33 * p->patch_a * p->patch_b / p->patch_h;
    double *heap = (double *)malloc(sizeof(double) * 3 * (size_t)n * P);
    if (!heap) return -1;
    double *b = heap, *st = b + (size_t)n * P, *sensor_t = st + (size_t)n * P;
    for (int i = 0; i < n; i++) {
        double al = mode_m[i] * M_PI / p->a, be = mode_n[i] * M_PI / p->b;
        for (int k = 0; k < P; k++) {
            double x1 = p->patch_x[k] - p->patch_a / 2, x2 = p->patch_x[k] + p->patch_a / 2;
            double y1 = p->patch_y[k] - p->patch_b / 2, y2 = p->patch_y[k] + p->patch_b / 2;
            double ix = (cos(al * x1) - cos(al * x2)) / al;
            double iy = (cos(be * y1) - cos(be * y2)) / be;
            double mu = (pow(al, 2) + pow(be, 2)) * ix * iy;
            b[i * P + k] = lambda * mu;
            st[i * P + k] = -(lambda * mu) / capacitance; /* S^T */
        }
    }
    to_modes(n, basis, b, P, actuator);
    to_modes(n, basis, st, P, sensor_t);
    for (int k = 0; k < P; k++)
        for (int i = 0; i < n; i++) sensor[k * n + i] = sensor_t[i * P + k];
    free(heap);
    return 0;
}

double plate_static_loop_gain(const Params *p, int n_terms) {
    double lambda = p->E_p * p->d31 * (p->h + p->patch_h) / (2.0 * (1.0 - p->nu_p));
    double capacitance = p->eps33 * p->patch_a * p->patch_b / p->patch_h;
    double rho_h = p->rho * p->h, D = p->E * pow(p->h, 3) / (12.0 * (1.0 - pow(p->nu, 2)));
    double radius = sqrt(4.0 * n_terms / (M_PI * p->a * p->b));
    int m_max = (int)(radius * p->a), n_max = (int)(radius * p->b);
    double g[P * P], b[P];
    memset(g, 0, sizeof g);
    for (int m = 1; m <= m_max; m++) /* the lattice points in the ellipse, m-major as numpy's */
        for (int n = 1; n <= n_max; n++) {
            if (pow(m / p->a, 2) + pow(n / p->b, 2) > pow(radius, 2)) continue;
            double al = m * M_PI / p->a, be = n * M_PI / p->b, k2 = pow(al, 2) + pow(be, 2);
            double stiffness = rho_h * p->a * p->b / 4.0 * (D / rho_h) * pow(k2, 2);
            for (int k = 0; k < P; k++) {
                double x1 = p->patch_x[k] - p->patch_a / 2, x2 = p->patch_x[k] + p->patch_a / 2;
                double y1 = p->patch_y[k] - p->patch_b / 2, y2 = p->patch_y[k] + p->patch_b / 2;
                double ix = (cos(al * x1) - cos(al * x2)) / al;
                double iy = (cos(be * y1) - cos(be * y2)) / be;
                b[k] = lambda * (k2 * ix * iy);
            }
            for (int k = 0; k < P; k++) /* -G_0 = B^T K^-1 B / C_p, its symmetric part */
                for (int l = 0; l < P; l++) g[k * P + l] += (b[k] / capacitance) * (b[l] / stiffness);
        }
    double sym[P * P], v[P * P], w[P];
    for (int k = 0; k < P; k++)
        for (int l = 0; l < P; l++) sym[k * P + l] = 0.5 * (g[k * P + l] + g[l * P + k]);
    symmetric_eigen(P, sym, v, w);
    return w[P - 1];
}

/* modes.natural_frequency and the modal mass of the bare plate's n modes */
static void bare_modes(int n, const int *mode_m, const int *mode_n, const Params *p,
                       double *omega, double *mass) {
    double rho_h = p->rho * p->h;
    double D = p->E * pow(p->h, 3) / (12.0 * (1.0 - pow(p->nu, 2)));
    for (int i = 0; i < n; i++) {
        double mm = mode_m[i], nm = mode_n[i];
        omega[i] = pow(M_PI, 2) * (pow(mm / p->a, 2) + pow(nm / p->b, 2)) * sqrt(D / rho_h);
        mass[i] = rho_h * p->a * p->b / 4.0;
    }
}

int plate_structure(PlateStructure *s, const Params *p, int nonlinear, char *why, size_t size) {
    memset(s, 0, sizeof *s);
    bare_modes(N, PLATE_MODE_M, PLATE_MODE_N, p, s->omega, s->mass);
    if (p->patch_model == PATCH_LAMINATE &&
        laminate_modes(N, PLATE_MODE_M, PLATE_MODE_N, s->omega, s->mass, &s->basis, p, why,
                       size) != 0)
        return -1;
    for (int i = 0; i < N; i++) s->stiffness[i] = s->mass[i] * (s->omega[i] * s->omega[i]);
    if (nonlinear) {
        if (membrane(s, p, why, size) != 0) return -1;
    } else {
        s->pair_term = (int *)calloc(1, sizeof(int));
        s->pair_val = (double *)calloc(1, sizeof(double));
        if (!s->pair_term || !s->pair_val) {
            snprintf(why, size, "out of memory");
            return -1;
        }
    }
    if (piezo(N, PLATE_MODE_M, PLATE_MODE_N, s->basis, p, s->actuator, s->sensor) != 0) {
        snprintf(why, size, "out of memory");
        return -1;
    }
    return 0;
}

int plate_modes(PlateModes *s, const Params *p, int count, const int *mode_m,
                const int *mode_n, char *why, size_t size) {
    memset(s, 0, sizeof *s);
    s->n = count;
    size_t n = (size_t)count;
    s->omega = (double *)calloc(n, sizeof(double));
    s->mass = (double *)calloc(n, sizeof(double));
    s->stiffness = (double *)calloc(n, sizeof(double));
    s->actuator = (double *)calloc(n * P, sizeof(double));
    s->sensor = (double *)calloc(n * P, sizeof(double));
    if (!s->omega || !s->mass || !s->stiffness || !s->actuator || !s->sensor) {
        snprintf(why, size, "out of memory");
        return -1;
    }
    bare_modes(count, mode_m, mode_n, p, s->omega, s->mass);
    if (p->patch_model == PATCH_LAMINATE &&
        laminate_modes(count, mode_m, mode_n, s->omega, s->mass, &s->basis, p, why, size) != 0)
        return -1;
    for (int i = 0; i < count; i++) s->stiffness[i] = s->mass[i] * (s->omega[i] * s->omega[i]);
    if (piezo(count, mode_m, mode_n, s->basis, p, s->actuator, s->sensor) != 0) {
        snprintf(why, size, "out of memory");
        return -1;
    }
    return 0;
}

void plate_modes_free(PlateModes *s) {
    double **arrays[] = {&s->omega, &s->mass, &s->stiffness, &s->basis, &s->actuator,
                         &s->sensor};
    for (size_t k = 0; k < sizeof arrays / sizeof arrays[0]; k++) {
        free(*arrays[k]);
        *arrays[k] = NULL;
    }
}

typedef struct {
    double key;
    int m, n;
} ModeKey;

static int by_frequency(const void *x, const void *y) {
    const ModeKey *a = (const ModeKey *)x, *b = (const ModeKey *)y;
    if (a->key != b->key) return a->key < b->key ? -1 : 1;
    if (a->m != b->m) return a->m < b->m ? -1 : 1;
    return (a->n > b->n) - (a->n < b->n);
}

int plate_lowest_modes(int count, double a, double b, int *mode_m, int *mode_n) {
    /* every mode among the count lowest has m <= count and n <= count */
    ModeKey *all = (ModeKey *)malloc(sizeof(ModeKey) * (size_t)count * count);
    if (!all) return -1;
    int k = 0;
    for (int m = 1; m <= count; m++)
        for (int n = 1; n <= count; n++, k++) {
            all[k].key = pow(m / a, 2) + pow(n / b, 2);
            all[k].m = m;
            all[k].n = n;
        }
    qsort(all, (size_t)k, sizeof *all, by_frequency);
    for (int i = 0; i < count; i++) {
        mode_m[i] = all[i].m;
        mode_n[i] = all[i].n;
    }
    free(all);
    return 0;
}

void plate_structure_free(PlateStructure *s) {
    free(s->basis);
    free(s->pair_term);
    free(s->pair_val);
    s->basis = NULL;
    s->pair_term = NULL;
    s->pair_val = NULL;
}
