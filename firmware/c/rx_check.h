/* Receive path of one node on one bus: the C99 twin of firmware/rx_check.py (RxChecker; the
 * checks, their order and the return codes are in its docstring).
 *
 * struct rx_checker has RxChecker's fields, same names (the node's name and the Python's
 * scratch list are left out: receive unpacks into its own stack array). The tables
 * (n_modules, max_delta, id_action, n_slots, codecs, slot_kind, slot_module, slot_id,
 * slot_timeout_us) are filled at init from the Python object (hil_sim/cfirmware.py
 * copy_to_c; the Python builds them from firmware/frames.py); on an MCU they are const data
 * generated the same way (a generator writes the struct's initialiser from the same Python
 * object, the state zero). Nothing checks the tables: they must be generated, not written by
 * hand (id_action's slots < n_slots, every codec within the limits of codec.h). No globals,
 * no malloc: one struct per node and bus, reentrant.
 *
 * Sizes: N_MAX = RX_MODULES_MAX = 64 modules. The most slots of one node: on the arm bus the
 * leader's HostCommand, HostTarget, the 2 tracker frames, the N - 1 other modules' ModuleTip
 * and all N FormationRef (its own included: the host sends it) = 2 N + 3 = 131 (the host
 * has 2 N + 2, a follower 2 N); on the HIL bus the plant's N pressure commands (a module
 * has 3). Frames of at most CODEC_SIGNALS_MAX signals and CODEC_BYTES_MAX bytes (codec.h).
 *
 * Time: now_us is the node's clock, a 32-bit microsecond counter (uint32_t) that wraps every
 * 2^32 us = 71.6 min; ages are (uint32_t)(now_us - slot_time_us), right across the wrap. So
 * the C is bit-exact with the Python (whose clock is an unbounded int) while every age stays
 * below 2^31 us (35.8 min): age_us saturates at INT32_MAX beyond, and an age of 2^32 us or
 * more aliases (a slot silent for 71.6 min would look young again; the node's stale faults
 * fire within a few cycles). A clock that goes back (not monotonic, outside the domain)
 * makes a slot stale here where the Python's negative age keeps it fresh. The counters
 * (counts, accepted, lost, slot_lost) are uint32_t and wrap modulo 2^32 where the Python's
 * grow; slot_seq wraps in both. can_id is SocketCAN's (bit 31 = extended frame: unknown
 * here); data_len is len(data) of the Python: the bytes readable at data (a CAN driver
 * passes its receive buffer's size; at most dlc bytes are read).
 *
 * Preemption (the same design as the Python's, see its docstring): rx_checker_receive runs in
 * the bus's CAN receive interrupt (arm and HIL interrupts at one priority, never nested, one
 * checker each) and is the only writer of its checker; the 1 kHz and 100 Hz tasks read it.
 * A task takes a slot's sample with rx_checker_copy_slot, never by reading raw[slot] while
 * the interrupt may rewrite it: slot_seq[slot] is incremented before the slot's raw,
 * counter, time and valid flag are written and again after (odd while a write is in
 * progress), and the reader copies raw[slot] into its own buffer and retries while the
 * sequence was odd or changed during the copy. The writer is never preempted by a reader, so
 * the retry ends (a reader must not run in a context that preempts receive). The sequence
 * and the slot are accessed through volatile pointers, which keeps the compiler from moving
 * the copy out of the check; that suffices on one core. A multi-core port adds barriers
 * (C11 atomics or __DMB()) around both sides. The other fields a task reads (counts,
 * accepted, lost, slot_lost, slot_time_us, slot_valid) are single words, each consistent
 * by itself. Check rx_checker_fresh before copying: a frame landing in between only makes
 * the copy newer.
 */
#ifndef SOFTARM_RX_CHECK_H
#define SOFTARM_RX_CHECK_H

#include <stdint.h>

#include "codec.h"

#define RX_IGNORED 0
#define RX_REJ_UNKNOWN_ID (-1)
#define RX_REJ_WRONG_SENDER (-2)
#define RX_REJ_DLC (-3)
#define RX_REJ_CRC (-4)
#define RX_REJ_RANGE (-5)
#define RX_REJ_REPEATED (-6)
#define RX_REJ_WRONG_SEQUENCE (-7)
#define RX_N_CODES 8 /* counts[] has one entry per code 0, -1, ..., -7 */
#define RX_DEFAULT_TIMEOUT_CYCLES 3
#define RX_DEFAULT_MAX_DELTA 7
#define RX_ID_SPACE 0x800 /* 11-bit identifiers */
#define RX_COUNTER_MODULUS 15
#define RX_ACT_UNKNOWN (-1) /* id_action entries below 0; >= 0 is the slot */
#define RX_ACT_WRONG_SENDER (-2)
#define RX_ACT_IGNORE (-3)
#define RX_MODULES_MAX 64
#define RX_SLOTS_MAX (2 * RX_MODULES_MAX + 3)

struct rx_checker {
    int32_t n_modules;
    int32_t max_delta;                  /* counter jumps 2..max_delta are losses */
    int16_t id_action[RX_ID_SPACE];     /* slot, or RX_ACT_* */
    int32_t n_slots;
    struct frame_codec codecs[RX_SLOTS_MAX];
    int32_t slot_kind[RX_SLOTS_MAX];    /* frames.KIND_* */
    int32_t slot_module[RX_SLOTS_MAX];  /* sender's module index, 0 = global frame */
    int32_t slot_id[RX_SLOTS_MAX];
    uint32_t slot_timeout_us[RX_SLOTS_MAX];
    int32_t raw[RX_SLOTS_MAX][CODEC_SIGNALS_MAX]; /* last accepted frame, codec.h raw format */
    uint32_t slot_time_us[RX_SLOTS_MAX];
    int32_t slot_counter[RX_SLOTS_MAX];
    uint8_t slot_valid[RX_SLOTS_MAX];
    uint32_t slot_lost[RX_SLOTS_MAX];
    uint32_t slot_seq[RX_SLOTS_MAX];    /* odd while receive writes the slot */
    uint32_t counts[RX_N_CODES];        /* counts[-code]; counts[0]: IGNORED */
    uint32_t accepted;
    uint32_t lost;
    int32_t last_slot;                  /* slot of the last accepted frame, -1 before */
};

/* slot of (kind, module index), -1 if this node does not receive it */
int32_t rx_checker_slot_of(const struct rx_checker *rx, int32_t kind, int32_t module);
/* check one frame: its kind (> 0) if accepted, RX_IGNORED, or an RX_REJ_* code (< 0) */
int32_t rx_checker_receive(struct rx_checker *rx, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us);
/* 1 if the slot holds data no older than its timeout */
int rx_checker_fresh(const struct rx_checker *rx, int32_t slot, uint32_t now_us);
/* age [us] of the slot's data, -1 if nothing was ever accepted (INT32_MAX from 2^31 us) */
int32_t rx_checker_age_us(const struct rx_checker *rx, int32_t slot, uint32_t now_us);
/* total rejected frames (every RX_REJ_* reason; not RX_IGNORED) */
uint32_t rx_checker_rejected(const struct rx_checker *rx);
/* a consistent copy of raw[slot] (codecs[slot].n_signals values) into dest; returns the
 * slot's alive counter of the same frame (see Preemption above) */
int32_t rx_checker_copy_slot(const struct rx_checker *rx, int32_t slot, int32_t *dest);

#endif
