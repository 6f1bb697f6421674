/* The family arm's world tip Jacobian: see family_jacobian.h and firmware/family_jacobian.py
 * (the reference, with the recursion). */
#include "family_jacobian.h"

#include <stddef.h>

#include "cc_kinematics.h"
#include "fixmath.h"
#include "linalg3.h"
#include "wide.h"

#define R24 INT64_C(8388608)
#define R30 INT64_C(536870912)
#define HALF_UNIT INT32_C(8388608) /* 1 << 23: the formation model's half unit vectors */

/* the recursion's arithmetic (int64, many live values) is kept out of the frames that call
 * cc_kinematics (cc_dls_solve_q24's is deep): a compiler inlining it would put its spills
 * under those calls */
#if defined(__GNUC__)
#define FJ_NOINLINE __attribute__((noinline))
#else
#define FJ_NOINLINE
#endif

/* floor((p0 + p1 + p2 + 2^(n-1)) / 2^n), 1 <= n <= 30, exactly, for |p_i| <= 2^62: each
 * product is split as h 2^n + l with 0 <= l < 2^n, so the sum (up to 3 2^62, as Python's
 * ints form it) is never formed in int64 */
static int64_t sum3_shr(int64_t p0, int64_t p1, int64_t p2, int n)
{
    int64_t mask = (INT64_C(1) << n) - 1;
    int64_t high = (p0 >> n) + (p1 >> n) + (p2 >> n);
    int64_t low = (p0 & mask) + (p1 & mask) + (p2 & mask) + (INT64_C(1) << (n - 1));
    return high + (low >> n);
}

/* R (x cross t) = R (0, -t_z, t_y) (Q24): -t_z is 2^31 for t_z = INT32_MIN, which the
 * Python's list holds and linalg3's int32 interface cannot, so the product is formed here
 * (the same sum as mat3_vec_q30_q24) */
FJ_NOINLINE void family_rot_x_cross(const int32_t r9[9], const int32_t t3[3], int32_t out3[3])
{
    int row;
    for (row = 0; row < 3; row++) {
        /* r (-t_z) = -(r t_z), |r t_z| <= 2^62: int32 products (mul_i32) */
        out3[row] = sat32(sum3_shr(0, -mul_i32(r9[3 * row + 1], t3[2]),
                                   mul_i32(r9[3 * row + 2], t3[1]), 30));
    }
}

/* floor((a xa + b xb + c xc + 2^22) / 2^23) exactly for |a|, |c| <= 2^38 + 1, |b| <= 2^31:
 * a xa and c xc may pass int64, so a = ah 2^23 + al with 0 <= al < 2^23 (c alike); then
 * |al xa|, |cl xc| < 2^54, |b xb| <= 2^62 and the low sum fits */
static int64_t mx_shr23(int64_t a, int32_t xa, int64_t b, int32_t xb, int64_t c, int32_t xc)
{
    int64_t ah = a >> 23;
    int64_t al = a - ah * HALF_UNIT;
    int64_t ch = c >> 23;
    int64_t cl = c - ch * HALF_UNIT;
    /* ah, ch (|.| <= 2^15 + 1), al, cl and b within int32 but b = 2^31: int32 products */
    int64_t bx = fits_bits(b, 31) ? mul_i32((int32_t)b, xb) : b * xb;
    int64_t low = mul_i32((int32_t)al, xa) + mul_i32((int32_t)cl, xc) + bx + (INT64_C(1) << 22);
    return mul_i32((int32_t)ah, xa) + mul_i32((int32_t)ch, xc) + (low >> 23);
}

/* row `row` of the new D in family_module_rows (R t, R (x cross t), R D already in sc->rt,
 * sc->rxt, sc->d_next; w the phi column's extra term): a leaf of its own, so its int64 spills
 * are never under the products' calls */
static FJ_NOINLINE void family_row(struct family_scratch *sc, int member, int32_t k, int32_t s, const int32_t w[3], int row)
{
    const int32_t *jp = sc->j2[member];
    const int32_t *rt = sc->rt;
    const int32_t *d_next = sc->d_next;
    int32_t *d = sc->d;
    int32_t x = sc->rxt[row];
    /* km x with km = -k for member 1: -(k x), |k x| <= 2^62 (2^31 x for k = INT32_MIN, as
     * Python) */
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
    d[3 * row] = sat32(col0 + d_next[3 * row]);
    d[3 * row + 1] = sat32(col1 + d_next[3 * row + 1]);
    d[3 * row + 2] = sat32(col2 + d_next[3 * row + 2]);
}

void family_module_rows(struct family_scratch *sc, int32_t member, int32_t k, int32_t s, const int32_t w[3])
{
    const int32_t *p = sc->p2[member];
    int32_t *t = sc->t;
    const int32_t *rt = sc->rt;
    int row;
    for (row = 0; row < 3; row++) {
        family_row(sc, member != 0, k, s, w, row);
    }
    t[0] = sat32((int64_t)p[0] + rt[0]);
    t[1] = sat32((int64_t)p[1] + rt[1]);
    t[2] = sat32((int64_t)p[2] + rt[2]);
}

/* the phi column's extra term of DESIGN.md's chain (the Python's _NO_TERM) */
static const int32_t no_term[3] = {0, 0, 0};

/* one module of the family recursion (module at distance dist, member 0 or 1): t = p + R t,
 * D = R D + [J_p + (x cross t) cols] with the member's sign (see firmware/family_jacobian.py) */
static FJ_NOINLINE void family_step(struct family_scratch *sc, int member, int32_t k, int32_t s)
{
    const int32_t *r = sc->r2[member];
    mat3_vec_q30_q24(r, sc->t, sc->rt);     /* R t */
    family_rot_x_cross(r, sc->t, sc->rxt);  /* R (x cross t) */
    mat3_mul_q30_qn(r, sc->d, sc->d_next);  /* R D */
    family_module_rows(sc, member, k, s, no_term);
}

void family_members(int32_t k, int32_t phi, int32_t s, struct family_scratch *sc)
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

void family_result(const struct family_scratch *sc, int32_t out9[9], int32_t tip3[3])
{
    int i;
    for (i = 0; i < 9; i++) {
        out9[i] = sc->d[i];
    }
    tip3[0] = sc->t[0];
    tip3[1] = sc->t[1];
    tip3[2] = sc->t[2];
}

void family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, int32_t alternating, struct family_scratch *sc, int32_t out9[9], int32_t tip3[3])
{
    int32_t dist;
    family_members(k, phi, s, sc);
    for (dist = 0; dist < modules; dist++) {
        family_step(sc, (alternating != 0 && (dist & 1) != 0) ? 1 : 0, k, s);
    }
    family_result(sc, out9, tip3);
}

int32_t branch_hint_q24(const int32_t *p_ref, int32_t j, int32_t in3[3], int32_t out3[3])
{
    const int32_t *ref = p_ref + (ptrdiff_t)3 * j;
    in3[0] = ref[0];
    in3[1] = ref[1];
    in3[2] = ref[2];
    cc_ik_position_q24(in3, 0, out3);
    return out3[1];
}

/* column e of D for module j (kj, sj its k, s Q24): D[:, e] = e_e + M_j x + R_j D [:, e] with
 * x = J^+ (e_e / 2) in sc->x (half unit: x 2) and R_j D in sc->d_next */
static FJ_NOINLINE void formation_column(struct formation_scratch *sc, int e, int32_t kj, int32_t sj)
{
    const int32_t *rt = sc->rt;
    const int32_t *rxt = sc->rxt;
    const int32_t *x = sc->x;
    int row;
    for (row = 0; row < 3; row++) {
        int64_t zrt;
        int64_t sx = (mul_i32(sj, rxt[row]) + R24) >> 24;
        int64_t kx = (mul_i32(kj, rxt[row]) + R24) >> 24;
        int64_t ident = row == e ? Q24_ONE : 0;
        if (row == 0) {
            zrt = -(int64_t)rt[1];
        } else if (row == 1) {
            zrt = rt[0];
        } else {
            zrt = 0;
        }
        /* x 2: half unit */
        sc->d[3 * row + e] = sat32(ident + mx_shr23(sx, x[0], zrt, x[1], kx, x[2])
                                   + sc->d_next[3 * row + e]);
    }
}

/* out9 = D J_p,N (Q24 x Q24) */
static FJ_NOINLINE void formation_product(const struct formation_scratch *sc, int32_t out9[9])
{
    const int32_t *d = sc->d;
    const int32_t *j_n = sc->j_n;
    int row;
    for (row = 0; row < 3; row++) {
        int32_t a0 = d[3 * row];
        int32_t a1 = d[3 * row + 1];
        int32_t a2 = d[3 * row + 2];
        int c;
        for (c = 0; c < 3; c++) {
            out9[3 * row + c] = sat32(sum3_shr(mul_i32(a0, j_n[c]), mul_i32(a1, j_n[3 + c]),
                                               mul_i32(a2, j_n[6 + c]), 24));
        }
    }
}

/* module j of the formation recursion but its columns: its configuration q_f on the hint's
 * branch, its tip p_f, rotation r_f and damped least-squares terms sc->dls (for the columns'
 * three solves; one pair of sines and cosines for the three, cc_frames_dls), R_j t,
 * R_j (x cross t), R_j D (sc->d_next), then t = p_f + R_j t (the columns read none of t) */
static FJ_NOINLINE void formation_module(struct formation_scratch *sc, int32_t modules, const int32_t *p_ref, int32_t j, const int32_t damp3_q30[3])
{
    static const int32_t free3[3] = {1, 1, 1};
    const int32_t *ref_n = p_ref + (ptrdiff_t)3 * (modules - 1);
    const int32_t *ref_j = p_ref + (ptrdiff_t)3 * j;
    int32_t *p_f = sc->p_f;
    int32_t *q_f = sc->q_f;
    int32_t *t = sc->t;
    int32_t *rt = sc->rt;
    int32_t hint;
    int c;
    for (c = 0; c < 3; c++) {
        p_f[c] = sat32((int64_t)sc->p_n[c] - ref_n[c] + ref_j[c]);
    }
    hint = cc_ik_position_phi_q24(ref_j, 0); /* branch_hint_q24's value: its IK's phi alone */
    cc_ik_position_q24(p_f, hint, q_f);
    cc_frames_dls(q_f[0], q_f[1], q_f[2], damp3_q30, free3, p_f, sc->r_f, &sc->dls);
    mat3_vec_q30_q24(sc->r_f, t, rt);
    family_rot_x_cross(sc->r_f, t, sc->rxt);
    mat3_mul_q30_qn(sc->r_f, sc->d, sc->d_next); /* R_j D */
    t[0] = sat32((int64_t)p_f[0] + rt[0]);
    t[1] = sat32((int64_t)p_f[1] + rt[1]);
    t[2] = sat32((int64_t)p_f[2] + rt[2]);
}

void formation_family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, const int32_t *p_ref, const int32_t damp3_q30[3], struct formation_scratch *sc, int32_t out9[9], int32_t tip3[3])
{
    int32_t *unit = sc->unit;
    int32_t j;
    int i;
    cc_tip_q24(k, phi, s, sc->p_n);
    cc_jacobian_q24(k, phi, s, sc->j_n);
    sc->t[0] = sc->p_n[0];
    sc->t[1] = sc->p_n[1];
    sc->t[2] = sc->p_n[2];
    for (i = 0; i < 9; i++) {
        sc->d[i] = (i & 3) == 0 ? Q24_ONE : 0;
    }
    /* modules < 2: no module but the leader, the loop (and p_ref) untouched */
    for (j = modules >= 2 ? modules - 2 : -1; j >= 0; j--) {
        int e;
        formation_module(sc, modules, p_ref, j, damp3_q30);
        /* column e of M_j J^+ is M_j x with x = J^+ e (half unit vectors keep x in range):
         * the Python's cc_dls_solve_q24 at q_f for each e, its q terms formed once */
        for (e = 0; e < 3; e++) {
            unit[0] = 0;
            unit[1] = 0;
            unit[2] = 0;
            unit[e] = HALF_UNIT;
            cc_dls_apply(&sc->dls, unit, sc->x);
            formation_column(sc, e, sc->q_f[0], sc->q_f[2]);
        }
    }
    formation_product(sc, out9);
    tip3[0] = sc->t[0];
    tip3[1] = sc->t[1];
    tip3[2] = sc->t[2];
}
