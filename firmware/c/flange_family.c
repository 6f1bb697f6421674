/* The flange-chained family arm's world tip Jacobian: see flange_family.h and
 * firmware/flange_family.py (the reference, line for line). */
#include "flange_family.h"

#include "cc_kinematics.h"
#include "fixmath.h"
#include "linalg3.h"

#define R24 INT64_C(8388608)
#define R30 INT64_C(536870912)

#if defined(__GNUC__)
#define FF_NOINLINE __attribute__((noinline))
#else
#define FF_NOINLINE
#endif

/* floor((p0 + p1 + 2^29) / 2^30) exactly for |p0|, |p1| <= 2^62 (their sum may pass int64):
 * each split as h 2^30 + l with 0 <= l < 2^30 */
static int64_t sum2_shr30(int64_t p0, int64_t p1)
{
    int64_t mask = (INT64_C(1) << 30) - 1;
    int64_t low = (p0 & mask) + (p1 & mask) + R30;
    return (p0 >> 30) + (p1 >> 30) + (low >> 30);
}

/* rows of R v for v = (0, -t_z, t_y) (cross == 0: R (x cross t)) or (-t_y, t_x, 0)
 * (cross == 1: R (z cross t)), Q30 x Q24 -> Q24: -t_z or -t_y is 2^31 at INT32_MIN, as the
 * Python's list holds it (r (-t) = -(r t)) */
static FF_NOINLINE void rot_cross(const int32_t r9[9], const int32_t t3[3], int cross, int32_t out3[3])
{
    int row;
    for (row = 0; row < 3; row++) {
        const int32_t *m = r9 + 3 * row;
        if (cross == 0) {
            out3[row] = sat32(sum2_shr30(-mul_i32(m[1], t3[2]), mul_i32(m[2], t3[1])));
        } else {
            out3[row] = sat32(sum2_shr30(-mul_i32(m[0], t3[1]), mul_i32(m[1], t3[0])));
        }
    }
}

/* (v_a, v_b) <- Rz(-phi) (v_a, v_b): (c v_a + sn v_b, c v_b - sn v_a) rounded (Q30 c, sn;
 * each product <= 2^61, so the sums fit int64) */
static FF_NOINLINE void rz_minus(int32_t c, int32_t sn, int32_t *va, int32_t *vb)
{
    int32_t x = *va;
    int32_t y = *vb;
    *va = sat32((mul_i32(c, x) + mul_i32(sn, y) + R30) >> 30);
    *vb = sat32((mul_i32(c, y) - mul_i32(sn, x) + R30) >> 30);
}

/* firmware/family_jacobian.py's _family_module_rows with w = sc->t (R_f (z cross t)): the
 * new D row by row, then t <- p_m + R t; k_m = -k for the mirrored member (k_m x formed as
 * -(k x), |k x| <= 2^62) */
static FF_NOINLINE void module_rows(struct family_scratch *sc, int member, int32_t s, int32_t k)
{
    const int32_t *jp = sc->j2[member];
    const int32_t *p = sc->p2[member];
    const int32_t *rt = sc->rt;
    const int32_t *w = sc->t;
    int32_t *d = sc->d;
    int row;
    for (row = 0; row < 3; row++) {
        int32_t x = sc->rxt[row];
        int64_t kx = mul_i32(k, x);
        int64_t col0 = jp[3 * row] + ((mul_i32(s, x) + R24) >> 24);
        int64_t col1;
        int64_t col2 = jp[3 * row + 2] + (((member ? -kx : kx) + R24) >> 24);
        if (row == 0) {
            col1 = (int64_t)jp[1] - rt[1] - w[0];
        } else if (row == 1) {
            col1 = (int64_t)jp[4] + rt[0] - w[1];
        } else {
            col1 = (int64_t)jp[7] - w[2];
        }
        if (member) {
            col0 = -col0;
            col1 = -col1;
        }
        d[3 * row] = sat32(col0 + sc->d_next[3 * row]);
        d[3 * row + 1] = sat32(col1 + sc->d_next[3 * row + 1]);
        d[3 * row + 2] = sat32(col2 + sc->d_next[3 * row + 2]);
    }
    sc->t[0] = sat32((int64_t)p[0] + rt[0]);
    sc->t[1] = sat32((int64_t)p[1] + rt[1]);
    sc->t[2] = sat32((int64_t)p[2] + rt[2]);
}

/* the two members (q and [-k, -phi, s]) and the recursion's start t = 0, D = 0 (the Python's
 * _family_members) */
static FF_NOINLINE void members(int32_t k, int32_t phi, int32_t s, struct family_scratch *sc)
{
    int i;
    cc_tip_q24(k, phi, s, sc->p2[0]);
    cc_rotation_q30(k, phi, s, sc->r2[0]);
    cc_jacobian_q24(k, phi, s, sc->j2[0]);
    cc_tip_q24(neg_sat(k), neg_sat(phi), s, sc->p2[1]);
    cc_rotation_q30(neg_sat(k), neg_sat(phi), s, sc->r2[1]);
    cc_jacobian_q24(neg_sat(k), neg_sat(phi), s, sc->j2[1]);
    for (i = 0; i < 9; i++) {
        sc->d[i] = 0;
    }
    sc->t[0] = 0;
    sc->t[1] = 0;
    sc->t[2] = 0;
}

void flange_family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, int32_t alternating, struct family_scratch *sc, int32_t out9[9], int32_t tip3[3])
{
    int32_t dist;
    int i;
    if (!alternating) {
        int32_t arc = sat32((int64_t)modules * s);
        cc_tip_q24(k, phi, arc, tip3);
        cc_jacobian_q24(k, phi, arc, out9);
        out9[2] = sat32((int64_t)modules * out9[2]);
        out9[5] = sat32((int64_t)modules * out9[5]);
        out9[8] = sat32((int64_t)modules * out9[8]);
        return;
    }
    members(k, phi, s, sc);
    for (dist = 0; dist < modules; dist++) {
        int member = (int)(dist & 1);
        const int32_t *r = sc->r2[member];
        int32_t c = r[0]; /* cos phi_m (R = Rz(phi) Rx(k s)) */
        int32_t sn = r[3]; /* sin phi_m */
        int32_t zxt[3];
        int col;
        rz_minus(c, sn, &sc->t[0], &sc->t[1]); /* t <- t' = Rz(-phi_m) t */
        mat3_vec_q30_q24(r, sc->t, sc->rt);    /* R t' = R_f t */
        rot_cross(r, sc->t, 0, sc->rxt);       /* R (x cross t') */
        rot_cross(r, sc->t, 1, zxt);           /* R (z cross t') = R_f (z cross t) */
        sc->t[0] = zxt[0];                     /* t <- it (the rows' w) */
        sc->t[1] = zxt[1];
        sc->t[2] = zxt[2];
        for (col = 0; col < 3; col++) {
            rz_minus(c, sn, &sc->d[col], &sc->d[col + 3]); /* D <- Rz(-phi_m) D */
        }
        mat3_mul_q30_qn(r, sc->d, sc->d_next); /* R_f D */
        module_rows(sc, member, s, k);
    }
    for (i = 0; i < 9; i++) {
        out9[i] = sc->d[i];
    }
    tip3[0] = sc->t[0];
    tip3[1] = sc->t[1];
    tip3[2] = sc->t[2];
}
