/* Chain addressing of one module: the C99 twin of firmware/addressing.py (the protocol, its
 * timing and its checks are in that docstring; this is the same state machine, step for step).
 *
 * State: an array of ADDR_STATE_LEN int64_t the caller owns (the Python's list, index for
 * index: ADDR_S_* below; 216 bytes), written by addr_init. int64_t holds a 30-bit serial
 * number and the module's clock [ms] as the Python's unbounded ints do for any run shorter
 * than 2^63 ms: the port widens its millisecond tick to 64 bits (a 32-bit tick wraps in 49.7
 * days), so every comparison of times is the Python's. The counters (ADDR_S_N_*) are
 * int64_t as well.
 *
 * addr_receive (a received frame) and addr_step (every ADDR_STEP_MS ms: the chain input in, at
 * most one frame out into buf) must not preempt each other: the receive interrupt queues the
 * two addressing IDs and the 1 kHz task drains the queue before addr_step. buf and data are
 * 8-byte frames; data_len is the bytes readable at data (at most ADDR_LENGTH are read).
 *
 * Static, reentrant (the state is the caller's), no float, no allocation; uses e2e.c for the
 * CRC and the alive counter. Bit-exact with the Python (tests/test_c_addressing.py).
 */
#ifndef SOFTARM_ADDRESSING_H
#define SOFTARM_ADDRESSING_H

#include <stdint.h>

/* the frames (firmware/frames.py) */
#define ADDR_ID_GRANT 0x030
#define ADDR_ID_CLAIM 0x031
#define ADDR_KIND_GRANT 12
#define ADDR_KIND_CLAIM 13
#define ADDR_SERIAL_BIT 12
#define ADDR_SERIAL_BITS 30
#define ADDR_ADDRESS_BIT 42
#define ADDR_VERDICT_BIT 49
#define ADDR_REASON_BIT 51
#define ADDR_OPEN 0
#define ADDR_GRANTED 1
#define ADDR_REJECTED 2
#define ADDR_REASON_NONE 0
#define ADDR_REASON_TAKEN 1
#define ADDR_REASON_NOT_ENABLED 2
#define ADDR_REASON_COLLISION 3
#define ADDR_SERIAL_MAX 0x3FFFFFFF

/* timing and limits */
#define ADDR_MAX 64
#define ADDR_LENGTH 8
#define ADDR_STEP_MS 1
#define ADDR_PERIOD_MS 20
#define ADDR_INVITE_FAST 50
#define ADDR_INVITE_SLOW_MS 200
#define ADDR_ARB_MS 2
#define ADDR_BASE_CLAIMS 2

/* phases */
#define ADDR_PH_WAIT 0
#define ADDR_PH_CLAIM 1
#define ADDR_PH_HELD 2
#define ADDR_PH_FAULT 3

/* addr_receive codes */
#define ADDR_NOT_ADDRESSING 0
#define ADDR_REJ_DLC (-1)
#define ADDR_REJ_CRC (-2)
#define ADDR_REJ_RANGE (-3)

/* state indices */
#define ADDR_S_SERIAL 0
#define ADDR_S_STRAP 1
#define ADDR_S_PHASE 2
#define ADDR_S_ADDRESS 3
#define ADDR_S_OFFER 4
#define ADDR_S_NEXT_TX 5
#define ADDR_S_TX_COUNT 6
#define ADDR_S_LAST_TX 7
#define ADDR_S_CHAIN_OUT 8
#define ADDR_S_SUCC 9
#define ADDR_S_CAND 10
#define ADDR_S_CAND_MS 11
#define ADDR_S_GRANT_PENDING 12
#define ADDR_S_REJ_PENDING 13
#define ADDR_S_REJ_ADDR 14
#define ADDR_S_REJ_SERIAL 15
#define ADDR_S_REJ_REASON 16
#define ADDR_S_COUNTER_GRANT 17
#define ADDR_S_COUNTER_CLAIM 18
#define ADDR_S_HELD_MS 19
#define ADDR_S_N_FRAME 20
#define ADDR_S_N_TAKEN 21
#define ADDR_S_N_NOT_ENABLED 22
#define ADDR_S_N_COLLISION 23
#define ADDR_S_N_LOST 24
#define ADDR_S_N_CLAIMS 25
#define ADDR_S_N_GRANTS 26
#define ADDR_STATE_LEN 27

int32_t addr_init(int64_t *st, int64_t serial, int32_t strap);
int32_t addr_receive(int64_t *st, int32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, int64_t now_ms, int32_t chain_in);
int32_t addr_step(int64_t *st, int64_t now_ms, int32_t chain_in, uint8_t *buf);

#endif
