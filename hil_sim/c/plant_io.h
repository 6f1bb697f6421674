/* The plant's side of the HIL I/O channel in C (host/nodes/plant_io.py's PlantIO): it packs
 * every module's sensor frames from the plant's readings (IEEE doubles) and checks and decodes
 * the modules' pressure commands, with the firmware's own codecs and receive checks
 * (firmware/c/codec.h, rx_check.h). Part of the simulator, not of the firmware: it is built
 * into the host extension only (hil_sim/cfirmware.py), never cross-built. Every frame it packs
 * is bit for bit PlantIO's (tests/test_cplant_io.py). */
#ifndef SOFTARM_PLANT_IO_H
#define SOFTARM_PLANT_IO_H

#include <stdint.h>

#include "codec.h"
#include "rx_check.h"

#define PLANT_IO_MODULES_MAX 64
#define PLANT_IO_FX 5 /* a HIL frame's values: Crc, Counter, three signals */

struct plant_io {
    int32_t modules;
    struct rx_checker rx;                         /* the pressure commands' receive checks */
    struct rx_store store;                        /* their slots */
    struct tx_frame pos[PLANT_IO_MODULES_MAX];    /* HilTipPosition_i: Q24 m */
    struct tx_frame rot[PLANT_IO_MODULES_MAX];    /* HilTipOrientation_i: Q30 quaternion x, y, z */
    struct tx_frame grav[PLANT_IO_MODULES_MAX];   /* HilGravity_i: Q24 m/s^2 */
    int32_t fx[PLANT_IO_FX];                      /* the frame being packed or decoded */
    int32_t raw[PLANT_IO_FX];
    double pressure_cmd_pa[PLANT_IO_MODULES_MAX][3]; /* each module's last accepted command [Pa] */
};

/* unit quaternion (x, y, z), w >= 0, of the row-major rotation matrix rot[9], as
 * host/nodes/packing.py's quaternion_xyz (same operations in the same order) */
void plant_io_quaternion_xyz(const double *rot, double *xyz);
/* round(value * 2^frac_bits) to nearest, ties to even (Python's round), into *out; 0 if it is
 * finite and within int32, else -1 and *out untouched */
int plant_io_to_fixed(double value, int frac_bits, int32_t *out);
/* pack every module's position (pos[3 i ..], m) and orientation (rot[9 i ..], row-major)
 * frames into io->pos[i], io->rot[i]; returns -1 - i for the first module i whose values are
 * not finite or beyond int32 in fixed point (no frame of it or later modules packed), else 0 */
int plant_io_pose_frames(struct plant_io *io, const double *pos, const double *rot);
/* pack every module's gravity frame (gravity[3 i ..], m/s^2) into io->grav[i]; as above */
int plant_io_gravity_frames(struct plant_io *io, const double *gravity);
/* one frame from a module: its receive check code (PlantIO.on_frame); an accepted pressure
 * command updates io->pressure_cmd_pa of its module (Q16 kPa -> Pa) */
int32_t plant_io_on_frame(struct plant_io *io, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us);

#endif
