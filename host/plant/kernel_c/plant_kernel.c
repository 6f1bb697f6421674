/* The plant's compiled kernel (see plant_kernel.h): host/plant/rod.py's ArmModel.evaluate,
 * lie.py's exp_se3 / dexp_se3 and integrator.py's MidpointIntegrator.step in C99.
 *
 * Where the numpy model stacks all modules into global (6 P x n) Jacobians, this one uses their
 * structure: the spatial Jacobian at a node of module i has the columns C_a (the whole of
 * module a's contribution) for a < i, a partial sum P_k for module i and zeros beyond, so
 * M = sum_k J_k^T W_k J_k and F = sum_k J_k^T wrench_k reduce to module blocks with tail sums
 * of the spatial inertias and wrenches (O(N^2 nm^2) for M instead of O(N^3)). Same quantities,
 * rounding aside. */
#include "plant_kernel.h"

#include <math.h>
#include <string.h>

/* coefficient table columns (lie.py coefficients()): A, B, C of exp; c1..c4 and d1..d4 of T */
enum { CA = 0, CB = 1, CC = 2, C1 = 3, D1 = 7, NCOEF = 11 };
/* per node of the work array: xi1 (6), xi2 (6), Omega (6), coefficients (NCOEF) */
enum { NODE_XI1 = 0, NODE_XI2 = 6, NODE_OMEGA = 12, NODE_COEF = 18, NODE_SIZE = 18 + NCOEF };

/* Offsets (in doubles) of the work array's parts. */
typedef struct {
    size_t node;     /* (P, NODE_SIZE) */
    size_t quad_p;   /* (Pq, 6, nm) partial spatial Jacobian columns of the node's module */
    size_t quad_msp; /* (Pq, 6, 6) spatial inertia Ad^-T W Ad^-1 */
    size_t quad_fsp; /* (Pq, 6) spatial wrench Ad^-T wrench */
    size_t tip_c;    /* (N, 6, nm) a module's whole spatial Jacobian columns */
    size_t zcol;     /* (6, nm) Z_i = sum_k Msp_k P_k + Tail C_i */
    size_t pcur;     /* (6, nm) running spatial Jacobian columns of the current module */
    size_t ycol;     /* (6, nm) Msp_k P_k */
    size_t block;    /* (nm, nm) an off-diagonal block of M */
    size_t rot;      /* (P, 9) frames of the corrector's midpoint state */
    size_t pos;      /* (P, 3) */
    size_t qm, vm;   /* (n) midpoint state */
    size_t mass;     /* (n, n) midpoint M (extrapolated or evaluated) */
    size_t force;    /* (n) midpoint F */
    size_t solve;    /* (n, n) the solve's matrix, then its Cholesky factor */
    size_t rhs;      /* (n) */
    size_t total;
} layout;

static layout carve(const sp_plant *p)
{
    const size_t nn = (size_t)(p->n_gauss + 1), nm = (size_t)p->nm;
    const size_t nodes = (size_t)p->n_modules * nn, quads = (size_t)p->n_modules * (nn - 1);
    const size_t n = (size_t)p->n_modules * nm;
    layout l;
    l.node = 0;
    l.quad_p = l.node + nodes * NODE_SIZE;
    l.quad_msp = l.quad_p + quads * 6 * nm;
    l.quad_fsp = l.quad_msp + quads * 36;
    l.tip_c = l.quad_fsp + quads * 6;
    l.zcol = l.tip_c + (size_t)p->n_modules * 6 * nm;
    l.pcur = l.zcol + 6 * nm;
    l.ycol = l.pcur + 6 * nm;
    l.block = l.ycol + 6 * nm;
    l.rot = l.block + nm * nm;
    l.pos = l.rot + nodes * 9;
    l.qm = l.pos + nodes * 3;
    l.vm = l.qm + n;
    l.mass = l.vm + n;
    l.force = l.mass + n * n;
    l.solve = l.force + n;
    l.rhs = l.solve + n * n;
    l.total = l.rhs + n;
    return l;
}

size_t sp_work_doubles(const sp_plant *p)
{
    return carve(p).total;
}

/* --- small vector algebra (3-vectors, twists [w; v], row-major 3x3) ----------------------- */

static void cross(const double *a, const double *b, double *out)
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* out = ad_a b = [w_a x w_b; v_a x w_b + w_a x v_b] (out may not alias a or b) */
static void ad_apply(const double *a, const double *b, double *out)
{
    double t[3];
    cross(a, b, out);
    cross(a + 3, b, out + 3);
    cross(a, b + 3, t);
    out[3] += t[0];
    out[4] += t[1];
    out[5] += t[2];
}

static void rot_apply(const double *r, const double *x, double *out)
{
    for (int i = 0; i < 3; ++i) {
        out[i] = r[3 * i] * x[0] + r[3 * i + 1] * x[1] + r[3 * i + 2] * x[2];
    }
}

static void rot_apply_t(const double *r, const double *x, double *out)
{
    for (int i = 0; i < 3; ++i) {
        out[i] = r[i] * x[0] + r[3 + i] * x[1] + r[6 + i] * x[2];
    }
}

/* out = Ad_g y = [R y_w; p x (R y_w) + R y_v] */
static void adjoint_apply(const double *r, const double *p, const double *y, double *out)
{
    double rv[3];
    rot_apply(r, y, out);
    cross(p, out, out + 3);
    rot_apply(r, y + 3, rv);
    out[3] += rv[0];
    out[4] += rv[1];
    out[5] += rv[2];
}

/* out = Ad_g^-1 y = [R^T y_w; R^T (y_v - p x y_w)] */
static void adjoint_inv_apply(const double *r, const double *p, const double *y, double *out)
{
    double d[3];
    cross(p, y, d);
    d[0] = y[3] - d[0];
    d[1] = y[4] - d[1];
    d[2] = y[5] - d[2];
    rot_apply_t(r, y, out);
    rot_apply_t(r, d, out + 3);
}

/* out = Ad_g^-T z = [R z_w + p x (R z_v); R z_v] (a body wrench in {S_0}) */
static void adjoint_inv_t_apply(const double *r, const double *p, const double *z, double *out)
{
    double m[3];
    rot_apply(r, z + 3, out + 3);
    cross(p, out + 3, m);
    rot_apply(r, z, out);
    out[0] += m[0];
    out[1] += m[1];
    out[2] += m[2];
}

/* --- lie.py: coefficient functions, exp, tangent operator --------------------------------- */

/* Coefficients (NCOEF) at rotation vector w: Taylor series in t^2 below the series limit,
 * closed forms at and above (lie.py coefficients / _closed_coefficients). */
static void coefficients(const sp_plant *p, const double *w, double *cf)
{
    const double th2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
    if (th2 < p->series_limit * p->series_limit) {
        for (int c = 0; c < NCOEF; ++c) {
            double acc = 0.0;
            for (int k = p->series_terms - 1; k >= 0; --k) {
                acc = acc * th2 + p->series[k * NCOEF + c];
            }
            cf[c] = acc;
        }
        return;
    }
    const double t = sqrt(th2), s = sin(t), c = cos(t);
    const double t2 = th2, t4 = t2 * t2;
    const double n1 = 4.0 - 4.0 * c - t * s, n2 = 4.0 * t - 5.0 * s + t * c;
    const double n3 = 2.0 - 2.0 * c - t * s, n4 = 2.0 * t - 3.0 * s + t * c;
    cf[CA] = s / t;
    cf[CB] = (1.0 - c) / t2;
    cf[CC] = (t - s) / (t2 * t);
    cf[C1] = -n1 / (2.0 * t2);
    cf[C1 + 1] = n2 / (2.0 * t2 * t);
    cf[C1 + 2] = -n3 / (2.0 * t4);
    cf[C1 + 3] = n4 / (2.0 * t4 * t);
    cf[D1] = -(t * (3.0 * s - t * c) - 2.0 * n1) / (2.0 * t4);
    cf[D1 + 1] = (t * n1 - 3.0 * n2) / (2.0 * t4 * t);
    cf[D1 + 2] = -(t * (s - t * c) - 4.0 * n3) / (2.0 * t4 * t2);
    cf[D1 + 3] = (t * n3 - 5.0 * n4) / (2.0 * t4 * t2 * t);
}

/* exp of twist om = [th; rho]: R (3x3) = (1 - B t^2) I + A W + B th th^T,
 * p = rho + B th x rho + C th x (th x rho) */
static void exp_se3(const double *om, const double *cf, double *r, double *pv)
{
    const double *w = om, *rho = om + 3;
    const double a = cf[CA], b = cf[CB], diag = 1.0 - b * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            r[3 * i + j] = b * w[i] * w[j];
        }
        r[4 * i] += diag;
    }
    r[1] -= a * w[2];
    r[2] += a * w[1];
    r[3] += a * w[2];
    r[5] -= a * w[0];
    r[6] -= a * w[1];
    r[7] += a * w[0];
    double wr[3], wwr[3];
    cross(w, rho, wr);
    cross(w, wr, wwr);
    for (int i = 0; i < 3; ++i) {
        pv[i] = rho[i] + b * wr[i] + cf[CC] * wwr[i];
    }
}

/* out = T(Omega) y = y + c1 X y + c2 X^2 y + c3 X^3 y + c4 X^4 y, X = ad_Omega */
static void dexp_apply(const double *om, const double *cf, const double *y, double *out)
{
    double u[6], nxt[6];
    memcpy(out, y, sizeof u);
    memcpy(u, y, sizeof u);
    for (int k = 0; k < 4; ++k) {
        ad_apply(om, u, nxt);
        memcpy(u, nxt, sizeof u);
        for (int i = 0; i < 6; ++i) {
            out[i] += cf[C1 + k] * u[i];
        }
    }
}

/* out = (d/dt T(Omega)) Omega_dot, exact (lie.py dexp_se3's rate) */
static void dexp_rate(const double *om, const double *cf, const double *od, double *out)
{
    double u[4][6], yu1[6], yu2[6], s[6], xs[6], yu3[6];
    ad_apply(om, od, u[0]);
    for (int k = 1; k < 4; ++k) {
        ad_apply(om, u[k - 1], u[k]);
    }
    ad_apply(od, u[0], yu1);
    ad_apply(od, u[1], yu2);
    ad_apply(od, u[2], yu3);
    ad_apply(om, yu1, s); /* X Y u1 */
    for (int i = 0; i < 6; ++i) {
        s[i] += yu2[i];
    }
    ad_apply(om, s, xs);
    const double tdot = om[0] * od[0] + om[1] * od[1] + om[2] * od[2];
    for (int i = 0; i < 6; ++i) {
        const double dsum = cf[D1] * u[0][i] + cf[D1 + 1] * u[1][i] + cf[D1 + 2] * u[2][i]
                            + cf[D1 + 3] * u[3][i];
        out[i] = dsum * tdot + cf[C1 + 1] * yu1[i] + cf[C1 + 2] * s[i]
                 + cf[C1 + 3] * (xs[i] + yu3[i]);
    }
}

/* --- rod.py: evaluation -------------------------------------------------------------------- */

/* out (6) = Phi (6, nm) x (nm) */
static void phi_apply(const double *phi, int nm, const double *x, double *out)
{
    for (int r = 0; r < 6; ++r) {
        double acc = 0.0;
        for (int c = 0; c < nm; ++c) {
            acc += phi[r * nm + c] * x[c];
        }
        out[r] = acc;
    }
}

/* Strains, Magnus twists, coefficients and node frames (rod.py ArmModel.frames). */
static void frames(const sp_plant *p, const double *q, double *node, double *rot, double *pos)
{
    const int nn = p->n_gauss + 1, nm = p->nm;
    double rk[9], pk[3], rp[3];
    for (int k = 0; k < p->n_modules * nn; ++k) {
        const int j = k % nn;
        const double *qi = q + (k / nn) * nm;
        double *nd = node + (size_t)k * NODE_SIZE, *xi1 = nd + NODE_XI1, *xi2 = nd + NODE_XI2;
        double *om = nd + NODE_OMEGA, br[6];
        phi_apply(p->phi1 + j * 6 * nm, nm, qi, xi1);
        phi_apply(p->phi2 + j * 6 * nm, nm, qi, xi2);
        xi1[5] += 1.0; /* xi_ref: straight at rest length */
        xi2[5] += 1.0;
        ad_apply(xi1, xi2, br);
        for (int i = 0; i < 6; ++i) {
            om[i] = p->half_h[j] * (xi1[i] + xi2[i]) + p->c_h2[j] * br[i];
        }
        coefficients(p, om, nd + NODE_COEF);
        exp_se3(om, nd + NODE_COEF, rk, pk);
        double *r = rot + 9 * (size_t)k, *x = pos + 3 * (size_t)k;
        if (k == 0) {
            memcpy(r, rk, sizeof rk);
            memcpy(x, pk, sizeof pk);
            continue;
        }
        const double *r0 = r - 9, *x0 = x - 3; /* g_k = g_{k-1} exp(Omega_k) */
        for (int a = 0; a < 3; ++a) {
            for (int b = 0; b < 3; ++b) {
                r[3 * a + b] = r0[3 * a] * rk[b] + r0[3 * a + 1] * rk[3 + b] + r0[3 * a + 2] * rk[6 + b];
            }
        }
        rot_apply(r0, pk, rp);
        for (int a = 0; a < 3; ++a) {
            x[a] = x0[a] + rp[a];
        }
    }
}

/* The node's wrench (rod.py): [0; m R^T g] - Ms zeta - [w x (I w); w x (m v)], weighted by the
 * Gauss weight (wms), for body velocity eta and acceleration zeta (moving) or at rest. */
static void body_wrench(const double *wms, const double *rot, const double *gravity,
                        const double *eta, const double *zeta, double *wrench)
{
    double gb[3], mom[3], cw[3];
    rot_apply_t(rot, gravity, gb);
    for (int i = 0; i < 3; ++i) {
        wrench[i] = 0.0;
        wrench[3 + i] = wms[3 + i] * gb[i];
    }
    if (eta == NULL) {
        return;
    }
    for (int i = 0; i < 6; ++i) {
        wrench[i] -= wms[i] * zeta[i];
    }
    for (int i = 0; i < 3; ++i) {
        mom[i] = wms[i] * eta[i];
    }
    cross(eta, mom, cw);
    for (int i = 0; i < 3; ++i) {
        wrench[i] -= cw[i];
        mom[i] = wms[3 + i] * eta[3 + i];
    }
    cross(eta, mom, cw);
    for (int i = 0; i < 3; ++i) {
        wrench[3 + i] -= cw[i];
    }
}

/* Msp (6x6) = Ad^-T diag(wms) Ad^-1 of the node frame (r, x), column by column. */
static void spatial_inertia(const double *r, const double *x, const double *wms, double *msp)
{
    double e[6], b[6], col[6];
    for (int c = 0; c < 6; ++c) {
        memset(e, 0, sizeof e);
        e[c] = 1.0;
        adjoint_inv_apply(r, x, e, b);
        for (int i = 0; i < 6; ++i) {
            b[i] *= wms[i];
        }
        adjoint_inv_t_apply(r, x, b, col);
        for (int i = 0; i < 6; ++i) {
            msp[6 * i + c] = col[i];
        }
    }
}

/* Per node: dOmega/dq, the spatial Jacobian columns, the spatial velocity and acceleration
 * (moving), and at the Gauss points the spatial inertia and wrench (rod.py evaluate). */
static void node_terms(const sp_plant *p, const layout *l, const double *v, int moving,
                       const double *rot, const double *pos)
{
    const int nn = p->n_gauss + 1, nm = p->nm;
    double *w = p->work;
    double vel[6] = {0}, acc[6] = {0}, *pcur = w + l->pcur;
    int quad = 0;
    for (int k = 0; k < p->n_modules * nn; ++k) {
        const int j = k % nn, mod = k / nn;
        const double *nd = w + l->node + (size_t)k * NODE_SIZE;
        const double *xi1 = nd + NODE_XI1, *xi2 = nd + NODE_XI2, *om = nd + NODE_OMEGA;
        const double *cf = nd + NODE_COEF, *r = rot + 9 * (size_t)k, *x = pos + 3 * (size_t)k;
        const double *ph1 = p->phi1 + j * 6 * nm, *ph2 = p->phi2 + j * 6 * nm;
        const double *vloc = v + mod * nm;
        double od[6] = {0}, dcol[6], a1[6], a2[6], tcol[6], wcol[6];
        if (j == 0) {
            memset(pcur, 0, sizeof(double) * 6 * (size_t)nm);
        }
        for (int c = 0; c < nm; ++c) {
            double c1[6], c2[6];
            for (int i = 0; i < 6; ++i) {
                c1[i] = ph1[i * nm + c];
                c2[i] = ph2[i * nm + c];
            }
            ad_apply(xi1, c2, a1);
            ad_apply(xi2, c1, a2);
            for (int i = 0; i < 6; ++i) {
                dcol[i] = p->half_h[j] * (c1[i] + c2[i]) + p->c_h2[j] * (a1[i] - a2[i]);
                od[i] += dcol[i] * vloc[c];
            }
            dexp_apply(om, cf, dcol, tcol);
            adjoint_apply(r, x, tcol, wcol);
            for (int i = 0; i < 6; ++i) {
                pcur[i * nm + c] += wcol[i];
            }
        }
        if (moving) {
            double x1d[6], x2d[6], odd[6], sigma[6], inc[6], rate[6], tod[6], br[6];
            phi_apply(ph1, nm, vloc, x1d);
            phi_apply(ph2, nm, vloc, x2d);
            ad_apply(x1d, x2d, odd);
            for (int i = 0; i < 6; ++i) {
                odd[i] *= 2.0 * p->c_h2[j];
            }
            dexp_apply(om, cf, od, tod);
            adjoint_apply(r, x, tod, sigma);
            ad_apply(vel, sigma, br); /* vel is still the previous node's: vel - sigma */
            dexp_rate(om, cf, od, rate);
            dexp_apply(om, cf, odd, tod);
            for (int i = 0; i < 6; ++i) {
                rate[i] += tod[i];
            }
            adjoint_apply(r, x, rate, inc);
            for (int i = 0; i < 6; ++i) {
                vel[i] += sigma[i];
                acc[i] += br[i] + inc[i];
            }
        }
        if (j == p->n_gauss) {
            memcpy(w + l->tip_c + (size_t)mod * 6 * (size_t)nm, pcur, sizeof(double) * 6 * (size_t)nm);
            continue;
        }
        const double *wms = p->wms + 6 * j;
        double eta[6] = {0}, zeta[6] = {0}, wrench[6];
        memcpy(w + l->quad_p + (size_t)quad * 6 * (size_t)nm, pcur, sizeof(double) * 6 * (size_t)nm);
        spatial_inertia(r, x, wms, w + l->quad_msp + 36 * (size_t)quad);
        if (moving) {
            adjoint_inv_apply(r, x, vel, eta);
            adjoint_inv_apply(r, x, acc, zeta);
        }
        body_wrench(wms, r, p->gravity, moving ? eta : NULL, zeta, wrench);
        adjoint_inv_t_apply(r, x, wrench, w + l->quad_fsp + 6 * (size_t)quad);
        ++quad;
    }
}

/* out (6, nm) = m (6, 6) b (6, nm) */
static void mul6(const double *m, const double *b, int nm, double *out)
{
    for (int i = 0; i < 6; ++i) {
        for (int c = 0; c < nm; ++c) {
            double acc = 0.0;
            for (int k = 0; k < 6; ++k) {
                acc += m[6 * i + k] * b[k * nm + c];
            }
            out[i * nm + c] = acc;
        }
    }
}

/* block (nm x nm) at (row0, col0) of mass (n x n) += a^T b, a and b (6, nm) */
static void add_at_b(const double *a, const double *b, int nm, int n, double *mass)
{
    for (int r = 0; r < nm; ++r) {
        for (int c = 0; c < nm; ++c) {
            double acc = 0.0;
            for (int k = 0; k < 6; ++k) {
                acc += a[k * nm + r] * b[k * nm + c];
            }
            mass[r * n + c] += acc;
        }
    }
}

/* M and F from the node terms: module blocks with tail sums, from the tip to the base. */
static void assemble(const sp_plant *p, const layout *l, double *mass, double *force)
{
    const int nm = p->nm, n = p->n_modules * nm, ng = p->n_gauss;
    double *w = p->work;
    double tail[36] = {0}, ftail[6] = {0};
    double *z = w + l->zcol, *y = w + l->ycol, *tc = w + l->block;
    memset(mass, 0, sizeof(double) * (size_t)n * (size_t)n);
    for (int i = p->n_modules - 1; i >= 0; --i) {
        const double *ci = w + l->tip_c + (size_t)i * 6 * (size_t)nm;
        double *mii = mass + (size_t)i * (size_t)nm * (size_t)(n + 1);
        mul6(tail, ci, nm, z);
        add_at_b(ci, z, nm, n, mii);
        for (int c = 0; c < nm; ++c) {
            double acc = 0.0;
            for (int k = 0; k < 6; ++k) {
                acc += ci[k * nm + c] * ftail[k];
            }
            force[i * nm + c] = acc;
        }
        for (int g = 0; g < ng; ++g) {
            const size_t quad = (size_t)i * (size_t)ng + (size_t)g;
            const double *pk = w + l->quad_p + quad * 6 * (size_t)nm;
            const double *msp = w + l->quad_msp + 36 * quad, *fsp = w + l->quad_fsp + 6 * quad;
            mul6(msp, pk, nm, y);
            add_at_b(pk, y, nm, n, mii);
            for (int e = 0; e < 6 * nm; ++e) {
                z[e] += y[e];
            }
            for (int c = 0; c < nm; ++c) {
                double acc = 0.0;
                for (int k = 0; k < 6; ++k) {
                    acc += pk[k * nm + c] * fsp[k];
                }
                force[i * nm + c] += acc;
            }
            for (int e = 0; e < 36; ++e) {
                tail[e] += msp[e];
            }
            for (int e = 0; e < 6; ++e) {
                ftail[e] += fsp[e];
            }
        }
        for (int r = 0; r < nm; ++r) { /* M_ii symmetric: its lower triangle mirrored */
            for (int c = r + 1; c < nm; ++c) {
                mii[r * n + c] = mii[c * n + r];
            }
        }
        for (int a = 0; a < i; ++a) { /* M_ai = C_a^T Z_i, M_ia its transpose */
            const double *ca = w + l->tip_c + (size_t)a * 6 * (size_t)nm;
            memset(tc, 0, sizeof(double) * (size_t)nm * (size_t)nm);
            add_at_b(ca, z, nm, nm, tc);
            for (int r = 0; r < nm; ++r) {
                for (int c = 0; c < nm; ++c) {
                    mass[(size_t)(a * nm + r) * (size_t)n + (size_t)(i * nm + c)] = tc[r * nm + c];
                    mass[(size_t)(i * nm + c) * (size_t)n + (size_t)(a * nm + r)] = tc[r * nm + c];
                }
            }
        }
    }
}

/* Frames at q into (rot, pos); with mass != NULL also M(q) and F(q, v) (rod.py evaluate). */
static void evaluate(sp_plant *p, const layout *l, const double *q, const double *v,
                     double *rot, double *pos, double *mass, double *force)
{
    frames(p, q, p->work + l->node, rot, pos);
    if (mass == NULL) {
        return;
    }
    int moving = 0;
    for (int i = 0; i < p->n_modules * p->nm; ++i) {
        moving |= v[i] != 0.0;
    }
    node_terms(p, l, v, moving, rot, pos);
    assemble(p, l, mass, force);
}

void sp_frames(sp_plant *p, const double *q)
{
    const layout l = carve(p);
    frames(p, q, p->work + l.node, p->rot, p->pos);
}

void sp_dynamics(sp_plant *p, const double *q, const double *v)
{
    const layout l = carve(p);
    evaluate(p, &l, q, v, p->rot, p->pos, p->scratch_mass, p->scratch_force);
}

/* --- integrator.py: the step --------------------------------------------------------------- */

/* sum_{k < n} a_k b_k in four interleaved partial sums (independent chains the compiler can
 * pipeline and pack into vector registers: the dot products are the solve's O(n^3) work) */
static double dot(const double *a, const double *b, int n)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int k = 0;
    for (; k + 4 <= n; k += 4) {
        s0 += a[k] * b[k];
        s1 += a[k + 1] * b[k + 1];
        s2 += a[k + 2] * b[k + 2];
        s3 += a[k + 3] * b[k + 3];
    }
    for (; k < n; ++k) {
        s0 += a[k] * b[k];
    }
    return (s0 + s1) + (s2 + s3);
}

/* (M + implicit) v1 = M v + h (F + f - K (q + h v / 4) - D_explicit v), by Cholesky (the
 * matrix is symmetric positive definite for a finite state; otherwise v1 becomes NaN). */
static void solve(sp_plant *p, const layout *l, const double *mass, const double *force)
{
    const int n = p->n_modules * p->nm;
    const double h = p->dt_s;
    double *a = p->work + l->solve, *b = p->work + l->rhs;
    for (int r = 0; r < n; ++r) {
        b[r] = dot(mass + (size_t)r * (size_t)n, p->v, n) + h * (force[r] + p->f[r] - p->stiffness[r] * (p->q[r] + 0.25 * h * p->v[r])
                          - p->d_explicit[r] * p->v[r]);
    }
    memcpy(a, mass, sizeof(double) * (size_t)n * (size_t)n);
    for (int r = 0; r < n; ++r) {
        a[(size_t)r * (size_t)(n + 1)] += p->implicit[r];
    }
    for (int c = 0; c < n; ++c) { /* lower factor L in place, L L^T = a */
        double *ac = a + (size_t)c * (size_t)n;
        const double d = ac[c] - dot(ac, ac, c);
        if (!(d > 0.0)) {
            for (int r = 0; r < n; ++r) {
                p->v1[r] = NAN;
            }
            return;
        }
        ac[c] = sqrt(d);
        for (int r = c + 1; r < n; ++r) {
            double *ar = a + (size_t)r * (size_t)n;
            ar[c] = (ar[c] - dot(ar, ac, c)) / ac[c];
        }
    }
    for (int r = 0; r < n; ++r) { /* L y = b */
        b[r] = (b[r] - dot(a + (size_t)r * (size_t)n, b, r)) / a[(size_t)r * (size_t)(n + 1)];
    }
    for (int r = n - 1; r >= 0; --r) { /* L^T v1 = y, by rows of L */
        const double *ar = a + (size_t)r * (size_t)n;
        const double x = b[r] / ar[r];
        p->v1[r] = x;
        for (int k = 0; k < r; ++k) {
            b[k] -= ar[k] * x;
        }
    }
    for (int r = 0; r < n; ++r) {
        p->q1[r] = p->q[r] + 0.5 * h * (p->v[r] + p->v1[r]);
    }
}

/* 0 if (q1, v1) is finite and within the limits; -1 non-finite; 1 + i: coordinate i beyond */
static int check(const sp_plant *p)
{
    const int n = p->n_modules * p->nm;
    for (int i = 0; i < n; ++i) {
        if (!isfinite(p->q1[i]) || !isfinite(p->v1[i])) {
            return -1;
        }
    }
    for (int i = 0; i < n; ++i) {
        if (!(fabs(p->q1[i]) <= p->limit[i])) {
            return 1 + i;
        }
    }
    return 0;
}

static int due(const sp_plant *p, double time_s)
{
    return p->hist_count == 0
           || time_s - p->hist_t[p->hist_last] >= p->every_s - 1e-9 * p->dt_s;
}

/* A full evaluation at (q, v) recorded at time_s as the newest (the oldest dropped); its frames
 * are the state's. */
static void record(sp_plant *p, const layout *l, const double *q, const double *v, double time_s)
{
    const size_t n = (size_t)(p->n_modules * p->nm);
    const int slot = p->hist_count == 0 ? 0 : 1 - p->hist_last;
    evaluate(p, l, q, v, p->rot, p->pos, p->hist_mass + (size_t)slot * n * n,
             p->hist_force + (size_t)slot * n);
    p->hist_t[slot] = time_s;
    p->hist_last = slot;
    p->hist_count = p->hist_count < 2 ? p->hist_count + 1 : 2;
}

int sp_step(sp_plant *p, double time_s)
{
    const layout l = carve(p);
    const size_t n = (size_t)(p->n_modules * p->nm);
    if (due(p, time_s)) {
        record(p, &l, p->q, p->v, time_s);
    }
    const int b = p->hist_last;
    const double *mb = p->hist_mass + (size_t)b * n * n, *fb = p->hist_force + (size_t)b * n;
    const double *mass = mb, *force = fb;
    if (p->hist_count == 2) { /* midpoint F (and M) by linear extrapolation in time */
        const double *ma = p->hist_mass + (size_t)(1 - b) * n * n;
        const double *fa = p->hist_force + (size_t)(1 - b) * n;
        const double c = (time_s + 0.5 * p->dt_s - p->hist_t[b]) / (p->hist_t[b] - p->hist_t[1 - b]);
        double *fm = p->work + l.force;
        for (size_t i = 0; i < n; ++i) {
            fm[i] = fb[i] + c * (fb[i] - fa[i]);
        }
        force = fm;
        if (p->extrapolate_mass) {
            double *mm = p->work + l.mass;
            for (size_t i = 0; i < n * n; ++i) {
                mm[i] = mb[i] + c * (mb[i] - ma[i]);
            }
            mass = mm;
        }
    }
    solve(p, &l, mass, force);
    int status = check(p);
    for (int pass = 0; pass < p->correctors && status == 0; ++pass) {
        double *qm = p->work + l.qm, *vm = p->work + l.vm;
        for (size_t i = 0; i < n; ++i) {
            qm[i] = 0.5 * (p->q[i] + p->q1[i]);
            vm[i] = 0.5 * (p->v[i] + p->v1[i]);
        }
        evaluate(p, &l, qm, vm, p->work + l.rot, p->work + l.pos, p->work + l.mass,
                 p->work + l.force);
        solve(p, &l, p->work + l.mass, p->work + l.force);
        status = check(p);
    }
    if (status != 0) {
        return status;
    }
    const double t1 = time_s + p->dt_s;
    p->end_full = due(p, t1);
    if (p->end_full) {
        record(p, &l, p->q1, p->v1, t1);
    } else {
        frames(p, p->q1, p->work + l.node, p->rot, p->pos);
    }
    return 0;
}

void sp_reset(sp_plant *p)
{
    p->hist_count = 0;
    p->hist_last = 0;
    p->end_full = 0;
}
