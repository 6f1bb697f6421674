/* Protection of the rarely sent commands against corrupted frames that pass the 8-bit CRC:
 * the C99 twin of firmware/command_guard.py (the reasoning is in its docstring).
 *
 * A receiver adopts a new value only once two consecutive frames of that ID carry it
 * (confirm_raw, then adopt_pending or drop_pending); targets are also checked for
 * plausibility (target_plausible_q24): within the arm's reach and no further than a bound
 * from the adopted target.
 *
 * The Python's guard_state(n) is an array the caller owns: GUARD_STATE_LEN(n) = 2 n + 2
 * int32_t, zeroed at initialisation (8 for a HostTarget or FormationRef_i guard of n = 3
 * values): [0, n) the adopted values, [n] 1 once a value has been adopted, [n + 1, 2 n + 1)
 * the pending values, [2 n + 1] 1 while one is pending. raw holds a frame's raw signal values
 * (the 17-bit signed positions of those frames, int32_t); the values read are raw[first ..
 * first + n - 1]. Flags in and out are 0 / 1 (a nonzero flag in the state or in had counts
 * as 1, as in the Python).
 *
 * Positions are Q24 [m] (the frames' raw values shifted to Q24). dist3_q24 returns int64_t:
 * the distance of two int32 vectors reaches 2^32.8. target_plausible_q24 takes the bounds as
 * int64_t, as the node computes them beyond int32: reach_q24 = N s_max (the paper law's
 * safety box has s_max = 100 m, so N s_max passes 2^31 from N = 2 on) and step_max_q24 =
 * TARGET_STEP_MAX times the host periods since the adopted target was last seen (unbounded).
 *
 * Static, reentrant (the state is the caller's), no float. The sum of squares of dist3_q24
 * passes 64 bits for differences beyond 2^31.6 (far outside any target: |target| <= 8 m is
 * 2^27) and takes an exact 128-bit square root there: bit-exact with the Python for every
 * int32 input and int64 bound (tests/test_c_command_guard.py).
 */
#ifndef SOFTARM_COMMAND_GUARD_H
#define SOFTARM_COMMAND_GUARD_H

#include <stdint.h>

#define GUARD_STATE_LEN(n) (2 * (n) + 2) /* int32_t of the state of a guard of n values */

int32_t confirm_raw(const int32_t *raw, int32_t first, int32_t n, int32_t *state);
int32_t matches_adopted(const int32_t *raw, int32_t first, int32_t n, const int32_t *state);
void adopt_pending(int32_t *state, int32_t n);
void drop_pending(int32_t *state, int32_t n);
int64_t dist3_q24(const int32_t a[3], const int32_t b[3]);
int32_t target_plausible_q24(const int32_t target[3], int64_t reach_q24, const int32_t previous[3], int32_t had, int64_t step_max_q24);

#endif
