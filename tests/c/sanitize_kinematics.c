/* Every function of firmware/c/linalg3.c and firmware/c/cc_kinematics.c on a pseudo-random
 * stream, for a build under -fsanitize=address,undefined (tests/test_c_kinematics.py, and
 * tests/test_c_fixmath.py, which runs every tests/c/sanitize_*.c): any overflow, shift out of
 * range or bad access aborts with the sanitizer's report. The values span every magnitude
 * (uniform bits shifted right by 0..31), so both the int64 fast paths and the exact wide
 * paths run. Prints a checksum of all results (modulo 2^64); tests/test_c_kinematics.py
 * draws the same stream in Python and checks that the Python firmware gives the same sum.
 * The first argument is the number of rounds (default 100000). */
#include <stdio.h>
#include <stdlib.h>

#include "cc_kinematics.h"
#include "linalg3.h"
#include "stream.h"

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 100000L;
    long n;
    int i;
    uint64_t sum = 0;
    int32_t m9[9];
    int32_t b9[9];
    int32_t v3[3];
    int32_t w3[3];
    int32_t p3[3];
    int32_t damp3[3];
    int32_t free3[3];
    int32_t rot9[9];
    int32_t out3[3];
    int32_t out9[9];
    for (n = 0; n < rounds; n++) {
        int32_t lam;
        int32_t x;
        int32_t y;
        int32_t z;
        int32_t theta;
        int32_t sn;
        int32_t cs;
        int32_t f;
        int32_t k;
        int32_t phi;
        int32_t s;
        int32_t hint;
        int use_rotation;
        fill(m9, 9);
        fill(b9, 9);
        fill(v3, 3);
        fill(w3, 3);
        mat3_vec_q30_q24(m9, v3, out3);
        sum += sum_of(out3, 3);
        mat3t_vec_q30_q24(m9, v3, out3);
        sum += sum_of(out3, 3);
        mat3_mul_q30_qn(m9, b9, out9);
        sum += sum_of(out9, 9);
        lam = next_value();
        dls3_solve_q24(b9, lam, w3, out3);
        sum += sum_of(out3, 3);
        x = next_value();
        y = next_value();
        z = next_value();
        for (i = 0; i < 9; i++) {
            out9[i] = 0;
        }
        sum += (uint64_t)quat_xyz_to_rot_q30(x, y, z, out9);
        sum += sum_of(out9, 9);
        theta = next_value();
        sn = next_value();
        cs = next_value();
        f = next_value();
        sum += (uint64_t)cc_f1_q30(theta, sn, cs) + (uint64_t)cc_f2_q30(theta, sn, cs);
        sum += (uint64_t)cc_f1p_q30(theta, sn, f) + (uint64_t)cc_f2p_q30(theta, cs, f);
        k = next_value();
        phi = next_value();
        s = next_value();
        sum += (uint64_t)cc_theta_q24(k, s);
        cc_tip_q24(k, phi, s, out3);
        sum += sum_of(out3, 3);
        cc_rotation_q30(k, phi, s, rot9);
        sum += sum_of(rot9, 9);
        cc_jacobian_q24(k, phi, s, out9);
        sum += sum_of(out9, 9);
        fill(damp3, 3);
        for (i = 0; i < 3; i++) {
            free3[i] = (int32_t)(next_u64() & 1u);
        }
        cc_dls_solve_q24(k, phi, s, damp3, v3, out3, free3);
        sum += sum_of(out3, 3);
        fill(p3, 3);
        hint = next_value();
        use_rotation = (int)(next_u64() & 1u);
        sum += (uint64_t)cc_ik_q24(p3, use_rotation ? rot9 : m9, hint, out3);
        sum += sum_of(out3, 3);
        sum += (uint64_t)cc_ik_position_q24(p3, hint, out3);
        sum += sum_of(out3, 3);
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
