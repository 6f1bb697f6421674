/* 3x3 fixed-point linear algebra for the kinematic laws: the C99 twin of firmware/linalg3.py
 * (the arm_mat_* of this project).
 *
 * Matrices are row-major int32_t[9], vectors int32_t[3]; outputs go into the caller's arrays
 * (an output may not alias an input, as in the Python). Formats are in the names: a Q30
 * rotation times a Q24 vector gives a Q24 vector, and so on. Static and reentrant, no float,
 * int64_t intermediates; bit-exact with the Python for every int32 input
 * (tests/test_c_kinematics.py): where a sum of products or a Python int would pass 64 bits
 * for inputs far outside the working range, it is formed exactly from split products.
 */
#ifndef SOFTARM_LINALG3_H
#define SOFTARM_LINALG3_H

#include <stdint.h>

void mat3_vec_q30_q24(const int32_t m9[9], const int32_t v3[3], int32_t out3[3]);
void mat3t_vec_q30_q24(const int32_t m9[9], const int32_t v3[3], int32_t out3[3]);
void mat3_mul_q30_qn(const int32_t a9[9], const int32_t b9[9], int32_t out9[9]);
void dls3_solve_q24(const int32_t jn9[9], int32_t lam_sq_q30, const int32_t w3[3], int32_t out3[3]);
int32_t quat_xyz_to_rot_q30(int32_t x, int32_t y, int32_t z, int32_t out9[9]);

#endif
