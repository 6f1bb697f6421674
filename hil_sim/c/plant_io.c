/* The plant's side of the HIL I/O channel (see plant_io.h). IEEE double arithmetic as the
 * Python's: the extension is built -std=c99, so no contraction into fused multiply-adds. */
#include "plant_io.h"

#include <math.h>

#include "frames.h"

#define Q24_BITS 24
#define Q30_BITS 30
#define KPA_Q16 65536.0

/* Python's max(0.0, x): x if x > 0, else 0 (NaN included) */
static double fmax0(double x)
{
    return x > 0.0 ? x : 0.0;
}

void plant_io_quaternion_xyz(const double *rot, double *xyz)
{
    double w = 0.5 * sqrt(fmax0(1.0 + rot[0] + rot[4] + rot[8]));
    double x;
    double y;
    double z;
    double norm;
    if (w > 1e-3) {
        x = (rot[7] - rot[5]) / (4.0 * w);
        y = (rot[2] - rot[6]) / (4.0 * w);
        z = (rot[3] - rot[1]) / (4.0 * w);
    } else { /* rotation by ~pi: from the largest diagonal element (the first of equal ones) */
        double v[3];
        int k = 0;
        int i;
        int j;
        if (rot[4] > rot[4 * k]) {
            k = 1;
        }
        if (rot[8] > rot[4 * k]) {
            k = 2;
        }
        i = (k + 1) % 3;
        j = (k + 2) % 3;
        v[k] = 0.5 * sqrt(fmax0(1.0 + rot[4 * k] - rot[4 * i] - rot[4 * j]));
        v[i] = (rot[3 * i + k] + rot[3 * k + i]) / (4.0 * v[k]);
        v[j] = (rot[3 * j + k] + rot[3 * k + j]) / (4.0 * v[k]);
        w = (rot[3 * j + i] - rot[3 * i + j]) / (4.0 * v[k]);
        x = v[0];
        y = v[1];
        z = v[2];
    }
    norm = sqrt(w * w + x * x + y * y + z * z);
    if (w / norm < 0.0) {
        xyz[0] = -(x / norm);
        xyz[1] = -(y / norm);
        xyz[2] = -(z / norm);
    } else {
        xyz[0] = x / norm;
        xyz[1] = y / norm;
        xyz[2] = z / norm;
    }
}

int plant_io_to_fixed(double value, int frac_bits, int32_t *out)
{
    double r = nearbyint(ldexp(value, frac_bits));
    if (!isfinite(r)) {
        return -1;
    }
    /* beyond int32: the codec saturates every signal of these frames to a range within int32,
     * as the Python saturates its unbounded integer */
    if (r >= 2147483647.0) {
        *out = INT32_MAX;
    } else if (r <= -2147483648.0) {
        *out = INT32_MIN;
    } else {
        *out = (int32_t)r;
    }
    return 0;
}

/* io->fx[2..4] of three values in Q(frac_bits); 0, or -1 if one is not finite */
static int three_fixed(struct plant_io *io, const double *v, int frac_bits)
{
    int k;
    for (k = 0; k < 3; k++) {
        if (plant_io_to_fixed(v[k], frac_bits, &io->fx[2 + k]) != 0) {
            return -1;
        }
    }
    return 0;
}

int plant_io_pose_frames(struct plant_io *io, const double *pos, const double *rot)
{
    double q[3];
    int32_t i;
    for (i = 0; i < io->modules; i++) {
        plant_io_quaternion_xyz(&rot[9 * i], q);
        if (three_fixed(io, &pos[3 * i], Q24_BITS) != 0) {
            return -1 - i;
        }
        (void)tx_frame_encode(&io->pos[i], io->fx);
        if (three_fixed(io, q, Q30_BITS) != 0) {
            return -1 - i;
        }
        (void)tx_frame_encode(&io->rot[i], io->fx);
    }
    return 0;
}

int plant_io_gravity_frames(struct plant_io *io, const double *gravity)
{
    int32_t i;
    for (i = 0; i < io->modules; i++) {
        if (three_fixed(io, &gravity[3 * i], Q24_BITS) != 0) {
            return -1 - i;
        }
        (void)tx_frame_encode(&io->grav[i], io->fx);
    }
    return 0;
}

int32_t plant_io_on_frame(struct plant_io *io, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us)
{
    struct rx_checker *rx = &io->rx;
    int32_t code = rx_checker_receive(rx, &io->store, can_id, dlc, data, data_len, now_us);
    if (code == KIND_HIL_PRESSURE_CMD) {
        int32_t slot = rx->last_slot;
        int32_t module = rx_checker_slot_module(rx, slot);
        int k;
        (void)rx_checker_copy_slot(rx, &io->store, slot, io->raw);
        frame_codec_to_fixed(rx_checker_codec(rx, slot), io->raw, io->fx);
        for (k = 0; k < 3; k++) {
            io->pressure_cmd_pa[module - 1][k] = (double)io->fx[2 + k] / KPA_Q16 * 1e3;
        }
    }
    return code;
}
