/* The exact bit length of a classic CAN frame in C (host/bus/bitlen.py's frame_length for
 * classic frames, which stays the reference): the simulated bus times every frame it carries
 * with it (hil_sim/simbus.py). Part of the simulator, not of the firmware: built into the host
 * extension only (hil_sim/cfirmware.py). */
#ifndef SOFTARM_FRAME_BITS_H
#define SOFTARM_FRAME_BITS_H

#include <stdint.h>

#define FRAME_BITS_TAIL 13 /* CRC delimiter, ACK slot and delimiter, EOF, intermission */

/* bits of a classic frame from SOF to the end of the intermission, stuff bits included (their
 * number in *stuff_bits): 11-bit ID (extended 0) or 29-bit (extended 1), remote 0 / 1, the DLC
 * field's code (data_len for a data frame), data_len <= 8 bytes; the caller checks the
 * arguments (bitlen.py names what is wrong) */
int32_t frame_bits_classic(uint32_t can_id, int32_t extended, int32_t remote, int32_t dlc_code,
                           const uint8_t *data, int32_t data_len, int32_t *stuff_bits);

#endif
