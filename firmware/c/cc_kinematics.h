/* Constant-curvature kinematics of ONE module in fixed point: the C99 twin of
 * firmware/cc_kinematics.py (the derivation is in its docstring).
 *
 * q = [k, phi, s]: curvature [1/m], bending-plane angle [rad], arc length [m], all Q24;
 * theta = k s (Q24 rad); R(q) = Rz(phi) Rx(theta), p(q) = s [sn f1, -c f1, f2]. Inputs and
 * outputs Q24 unless named _q30; outputs go into the caller's arrays. Static and reentrant,
 * no float, int64_t intermediates (128-bit ones only where the Python's ints can pass 64
 * bits: s beyond ~22 m, extreme arguments); bit-exact with the Python for every int32 input
 * (tests/test_c_kinematics.py). free3 entries are flags: 0 freezes the coordinate, 1 (any
 * nonzero) leaves it free, as the Python's 0/1 factors.
 */
#ifndef SOFTARM_CC_KINEMATICS_H
#define SOFTARM_CC_KINEMATICS_H

#include <stdint.h>

#define SERIES_LIMIT_Q24 INT32_C(8388608)  /* |theta| < 0.5 rad uses the Taylor series */
#define STRAIGHT_SIN_Q30 UINT64_C(107374)  /* |sin theta| < 1e-4: bending plane from the hint */
#define STRAIGHT_RADIAL_Q24 UINT64_C(16)   /* |p_xy| below ~1 um: bending plane from the hint */
#define IK_OK 0
#define IK_STRAIGHT 1 /* phi taken from the hint (bending plane undefined) */

int32_t cc_f1_q30(int32_t theta, int32_t sin_q30, int32_t cos_q30);
int32_t cc_f2_q30(int32_t theta, int32_t sin_q30, int32_t cos_q30);
int32_t cc_f1p_q30(int32_t theta, int32_t sin_q30, int32_t f1_q30);
int32_t cc_f2p_q30(int32_t theta, int32_t cos_q30, int32_t f2_q30);
int32_t cc_theta_q24(int32_t k, int32_t s);
void cc_tip_q24(int32_t k, int32_t phi, int32_t s, int32_t out3[3]);
void cc_rotation_q30(int32_t k, int32_t phi, int32_t s, int32_t out9[9]);
void cc_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t out9[9]);
void cc_dls_solve_q24(int32_t k, int32_t phi, int32_t s, const int32_t damp3_q30[3], const int32_t v3[3], int32_t out3[3], const int32_t free3[3]);

/* cc_dls_solve_q24 in two parts, for several tip velocities at one q (C only; the leader's
 * formation model solves three): cc_dls_prepare forms every term that depends on q, the
 * damping and free3 alone, cc_dls_apply the rates of one v3 from them; prepare then apply is
 * cc_dls_solve_q24, value for value. t: phi's cosine and sine (Q30), s (Q24), f1, f1', f2'
 * (0 if k is frozen), sin and cos theta (0 if s is frozen) (Q30); the 2x2 (k, s) block's
 * s^2 (Q24 m^2), m11, m12, m22 and its determinant (Q30). */
#define CC_DLS_TERMS 8
struct cc_dls {
    int32_t t[CC_DLS_TERMS];
    int32_t damp_phi_q30;
    int32_t free_phi;
    int64_t s2;
    int64_t m11;
    int64_t m12;
    int64_t m22;
    int64_t det;
};
void cc_dls_prepare(int32_t k, int32_t phi, int32_t s, const int32_t damp3_q30[3], const int32_t free3[3], struct cc_dls *dls);
void cc_dls_apply(const struct cc_dls *dls, const int32_t v3[3], int32_t out3[3]);
/* C only: out3[1] of cc_ik_position_q24(p3, phi_hint, out3), the bending plane alone (the
 * arc not formed; the formation model's branch hints) */
int32_t cc_ik_position_phi_q24(const int32_t p3[3], int32_t phi_hint);
/* C only: cc_tip_q24 -> out3, cc_rotation_q30 -> out9 and cc_dls_prepare -> dls at one q, from
 * one pair of sines and cosines (the formation model needs all three of each module) */
void cc_frames_dls(int32_t k, int32_t phi, int32_t s, const int32_t damp3_q30[3], const int32_t free3[3], int32_t out3[3], int32_t out9[9], struct cc_dls *dls);
int32_t cc_ik_q24(const int32_t p3[3], const int32_t r9[9], int32_t phi_hint, int32_t out3[3]);
int32_t cc_ik_position_q24(const int32_t p3[3], int32_t phi_hint, int32_t out3[3]);

#endif
