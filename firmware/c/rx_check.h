/* Receive path of one node on one bus: the C99 twin of firmware/rx_check.py (RxChecker; the
 * checks, their order and the return codes are in its docstring).
 *
 * Memory: the Python's RxChecker is split four ways, const data (flash) and state (RAM) apart,
 * so that an MCU keeps only what changes in RAM (the sizes below are a Cortex-M0+'s at
 * N_MAX = 64; a 64-bit host's pointers add a few bytes). No globals, no malloc; every
 * function is reentrant and works on the structs it is given.
 *
 * - struct rx_checker (RAM, 48 bytes on a 32-bit MCU): one bus's counters (counts, accepted,
 *   lost, last_slot: RxChecker's fields of the same names) and a pointer to its const tables.
 * - struct rx_tables (const, 144 bytes): one bus's n_modules, max_delta, n_slots, where its
 *   slots start in the node's slot store (first), and RxChecker.id_action as ID ranges:
 *   n_ranges entries, sorted by ID, disjoint; an ID in no range is RX_ACT_UNKNOWN, one in a
 *   range has the range's action (RX_ACT_*), or for a range of slots slot action + (ID -
 *   first_id). rx_checker_receive finds an ID by binary search (at most 5 steps for the 20
 *   ranges). A node of the protocol needs at most 16 ranges (the HIL bus of a module; 13 on
 *   the arm bus), whatever N.
 * - struct rx_slot_tables (const, 1,140 bytes): the per-slot constants of every slot of a
 *   node's checkers, by store index (the checker's first + the slot): ID, kind, sender's
 *   module, the index of its codec in codecs[] (one const struct frame_codec per frame
 *   layout: at most 8 in a node, ModuleTip_01 .. _64 and FormationRef_i share one), the index
 *   of its timeout in timeouts_us[] (one entry per distinct timeout), and where its frame's
 *   bytes lie in the store (slot_data[s] .. slot_data[s + 1] - 1).
 * - struct rx_store (RAM, 3,192 bytes): the state of every slot of a node's checkers, by
 *   store index: time, valid flag, losses and sequence (RxChecker's slot_time_us,
 *   slot_valid, slot_lost, slot_seq) and the last accepted frame's bytes, the signals' part of
 *   it (8 bytes of a classic frame, 14 of the FD tip frame's 16), from which the raw values
 *   (RxChecker.raw[slot]) are unpacked on copy and the alive counter (RxChecker.slot_counter,
 *   raw[1]) is read. The arm and the sensor checkers of a module share one store (the 3
 *   sensor slots first, so that a topology change re-lays out the arm bus's behind them:
 *   rx_checker_retable), so that neither is sized for the other: RX_STORE_SLOTS slots and
 *   RX_STORE_BYTES bytes hold the largest node of a 64-module arm on either bus profile.
 *   Every function that reads or writes slot state takes the store as an argument.
 *
 * The binding (hil_sim/cimage.py) builds the const structs from the Python objects with
 * ffi.new, one each, and copies the Python's state into the RAM ones; a generator writes the
 * same structs as an MCU's initialisers (const ones into flash, the state zero but for
 * last_slot = -1). Nothing checks the tables at run time: they must be generated, not written
 * by hand (ranges sorted and disjoint, slots < n_slots, first + n_slots <= RX_STORE_SLOTS,
 * every slot's bytes within the store and at least its codec's signals, codecs within the
 * limits of codec.h).
 *
 * Sizes: N_MAX = RX_MODULES_MAX = 64 modules. The most slots of one checker: on the arm bus the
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
 * checker each; the two write disjoint slots of the store) and is the only writer of its
 * checker and its slots; the 1 kHz and 100 Hz tasks read them. A task takes a slot's sample
 * with rx_checker_copy_slot, never by reading the slot's bytes while the interrupt may
 * rewrite them: slot_seq[s] is incremented before the slot's bytes, time and valid flag are
 * written and again after (odd while a write is in progress), and the reader copies the
 * bytes into its own buffer and retries while the sequence was odd or changed during the
 * copy; it unpacks its copy afterwards. The writer is never preempted by a reader, so the
 * retry ends (a reader must not run in a context that preempts receive). The sequence and
 * the slot are accessed through volatile pointers, which keeps the compiler from moving the
 * copy out of the check; that suffices on one core. A multi-core port adds barriers (C11
 * atomics or __DMB()) around both sides. The other fields a task reads (counts, accepted,
 * lost, slot_lost, slot_time_us, slot_valid, the counter byte rx_checker_counter reads) are
 * single words or bytes, each consistent by itself. Check rx_checker_fresh before copying:
 * a frame landing in between only makes the copy newer.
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
#define RX_ACT_UNKNOWN (-1) /* an ID's action below 0; >= 0 is the slot */
#define RX_ACT_WRONG_SENDER (-2)
#define RX_ACT_IGNORE (-3)
#define RX_MODULES_MAX 64
#define RX_SLOTS_MAX (2 * RX_MODULES_MAX + 3) /* slots of one checker: the leader's arm bus */
#define RX_STORE_SLOTS (RX_SLOTS_MAX + 3) /* a module's arm slots and its 3 sensor frames */
/* bytes of those slots' frames: the FD arm bus's leader (63 tips of 14 bytes, 68 frames of
 * 8) and its 3 sensor frames of 8 (the host's FD arm bus needs 1,424); a port that runs the
 * classic profile only may define it as 1,072 (131 + 3 frames of 8): 378 bytes less RAM */
#ifndef RX_STORE_BYTES
#define RX_STORE_BYTES ((RX_MODULES_MAX - 1) * 14 + (RX_MODULES_MAX + 4) * 8 + 3 * 8)
#endif
#define RX_RANGES_MAX 20 /* ID ranges of one checker (a node of the protocol needs 16) */
#define RX_CODECS_MAX 8 /* frame layouts a node receives */
#define RX_TIMEOUTS_MAX 8 /* distinct timeouts of a node's slots */

/* IDs first_id .. last_id (11-bit) and their action: >= 0: first_id's slot, the next IDs the
 * next slots; < 0: RX_ACT_* for all */
struct rx_range {
    uint16_t first_id;
    uint16_t last_id;
    int16_t action;
};

/* const: the per-slot constants of a node's slots, by store index */
struct rx_slot_tables {
    uint16_t slot_id[RX_STORE_SLOTS];           /* 11-bit ID */
    uint16_t slot_data[RX_STORE_SLOTS + 1];     /* the slot's bytes in rx_store.data: from here
                                                 * to the next entry */
    uint8_t slot_kind[RX_STORE_SLOTS];          /* frames.KIND_* */
    uint8_t slot_module[RX_STORE_SLOTS];        /* sender's module index, 0 = global frame */
    uint8_t slot_codec[RX_STORE_SLOTS];         /* index into codecs */
    uint8_t slot_timeout[RX_STORE_SLOTS];       /* index into timeouts_us */
    uint32_t timeouts_us[RX_TIMEOUTS_MAX];      /* data age limits [us] */
    const struct frame_codec *codecs[RX_CODECS_MAX];
};

/* const: one checker's tables */
struct rx_tables {
    const struct rx_slot_tables *slots;
    int32_t n_modules;
    int32_t max_delta;                  /* counter jumps 2..max_delta are losses */
    int32_t n_slots;
    int32_t first;                      /* store index of the checker's slot 0 */
    int32_t n_ranges;
    struct rx_range ranges[RX_RANGES_MAX];
};

/* RAM: the state of a node's slots, by store index */
struct rx_store {
    uint32_t slot_time_us[RX_STORE_SLOTS];  /* receive time of the last accepted frame */
    uint32_t slot_seq[RX_STORE_SLOTS];      /* odd while receive writes the slot */
    uint32_t slot_lost[RX_STORE_SLOTS];     /* frames lost (counter jumps) */
    uint8_t slot_valid[RX_STORE_SLOTS];     /* 1 once a frame was accepted */
    uint8_t data[RX_STORE_BYTES];           /* each slot's last accepted frame (buf format) */
};

/* RAM: one checker's counters */
struct rx_checker {
    const struct rx_tables *tables;
    uint32_t counts[RX_N_CODES];        /* counts[-code]; counts[0]: IGNORED */
    uint32_t accepted;
    uint32_t lost;
    int32_t last_slot;                  /* slot of the last accepted frame, -1 before */
    /* receive's unpacked frame (the Python's _scratch): only this checker's receive, in its
     * bus's receive interrupt, uses it, so it is not on that interrupt's stack */
    int32_t scratch[CODEC_SIGNALS_MAX];
};

/* slot of (kind, module index), -1 if this node does not receive it */
int32_t rx_checker_slot_of(const struct rx_checker *rx, int32_t kind, int32_t module);
/* what receive does with an 11-bit ID: its slot (>= 0) or RX_ACT_* (RxChecker.id_action) */
int32_t rx_checker_action(const struct rx_checker *rx, uint32_t can_id);
/* check one frame: its kind (> 0) if accepted, RX_IGNORED, or an RX_REJ_* code (< 0) */
int32_t rx_checker_receive(struct rx_checker *rx, struct rx_store *store, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us);
/* 1 if the slot holds data no older than its timeout */
int rx_checker_fresh(const struct rx_checker *rx, const struct rx_store *store, int32_t slot, uint32_t now_us);
/* age [us] of the slot's data, -1 if nothing was ever accepted (INT32_MAX from 2^31 us) */
int32_t rx_checker_age_us(const struct rx_checker *rx, const struct rx_store *store, int32_t slot, uint32_t now_us);
/* total rejected frames (every RX_REJ_* reason; not RX_IGNORED) */
uint32_t rx_checker_rejected(const struct rx_checker *rx);
/* a consistent copy of the slot's raw values (its codec's n_signals, codec.h raw format) into
 * dest; returns the slot's alive counter of the same frame, dest[1] (see Preemption above) */
int32_t rx_checker_copy_slot(const struct rx_checker *rx, const struct rx_store *store, int32_t slot, int32_t *dest);
/* the alive counter of the slot's last accepted frame (RxChecker.slot_counter; 0 before) */
int32_t rx_checker_counter(const struct rx_checker *rx, const struct rx_store *store, int32_t slot);
/* the slot's constants: codec, ID, sender's module index, timeout [us] */
const struct frame_codec *rx_checker_codec(const struct rx_checker *rx, int32_t slot);
int32_t rx_checker_slot_id(const struct rx_checker *rx, int32_t slot);
int32_t rx_checker_slot_module(const struct rx_checker *rx, int32_t slot);
uint32_t rx_checker_timeout_us(const struct rx_checker *rx, int32_t slot);
/* The checker re-laid out by ``tables`` (a run-time topology change, node.c; the Python's
 * RxChecker.carry_from into the checker of the new arm): every slot of ``tables`` whose ID
 * the current tables also receive takes that slot's time, sequence, losses, validity and
 * frame bytes, the others start empty; the counters carry on and last_slot is -1. In place,
 * in the one store, with nothing allocated: the slots both tables hold come in the same
 * order in both and have the same byte counts (the binding checks it when it builds the
 * tables), so moving those that go down in ascending order and those that go up in
 * descending order never overwrites one not yet moved. Neither tables' slots overlap another
 * checker's in the store (a node's arm slots follow its 3 sensor slots in every topology:
 * hil_sim/cnode.py). Not reentrant with this checker's receive: the caller masks it. */
void rx_checker_retable(struct rx_checker *rx, struct rx_store *store, const struct rx_tables *tables);

#endif
