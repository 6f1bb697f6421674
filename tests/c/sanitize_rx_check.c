/* Every function of firmware/c/rx_check.c under -fsanitize=address,undefined
 * (tests/test_c_rx_check.py, and tests/test_c_fixmath.py, which runs every tests/c/sanitize_*.c).
 *
 * Default mode, `sanitize_rx_check [rounds]` (default 20000): a random checker (random_checker:
 * up to 8 slots of random frame layouts, random ID actions as ID ranges, timeouts, kinds and
 * counter jumps, with its own const tables and slot store)
 * fed a random stream: valid frames with counters advancing or jumping, bit flips, wrong DLCs,
 * short buffers, repeats, random and extended IDs, valid CRCs over random values, silences
 * beyond every timeout, on a clock that wraps past 2^32 us. Prints a checksum of every return
 * code, counter and copied slot (modulo 2^64); tests/test_c_rx_check.py draws the same stream
 * in Python and checks that the Python firmware gives the same sum.
 *
 * Preemption mode, `sanitize_rx_check preempt [interrupts]` (default 20000): SIGALRM every
 * 50 us plays the CAN receive interrupt, packing and receiving a frame whose three values and
 * counter all follow from one sequence number; the main loop plays the task, copying the slot
 * with rx_checker_copy_slot and, every other time, without the lock (byte by byte, slowed
 * so that an interrupt hits it as often, then unpacked). Prints the interrupts, the locked copies an
 * interrupt overlapped (the slot's sequence changed during the call), the torn samples
 * copy_slot returned (must be 0) and those the unlocked copy got. */
#define _XOPEN_SOURCE 700

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/time.h>

#include "e2e.h"
#include "random_codec.h"
#include "rx_check.h"
#include "stream.h"

#define RANDOM_ACTIONS 12 /* IDs given a random action (beside the slots' IDs) */

/* one checker with its const structs and a slot store of its own */
struct checker {
    struct rx_checker rx;
    struct rx_tables tables;
    struct rx_slot_tables slots;
    struct rx_store store;
    struct frame_codec codecs[RX_CODECS_MAX];
};

/* bytes of a frame of codec c that hold its signals */
static int32_t signal_bytes(const struct frame_codec *c)
{
    int32_t most = 0;
    int k;
    for (k = 0; k < c->n_signals; k++) {
        int32_t end = (c->start[k] + c->size[k] + 7) / 8;
        most = end > most ? end : most;
    }
    return most;
}

/* action[] (one per 11-bit ID) as the tables' ID ranges (hil_sim/cimage.py id_ranges) */
static void set_ranges(struct rx_tables *t, const int16_t *action)
{
    int id;
    t->n_ranges = 0;
    for (id = 0; id < RX_ID_SPACE; id++) {
        struct rx_range *last = t->n_ranges > 0 ? &t->ranges[t->n_ranges - 1] : NULL;
        if (action[id] == RX_ACT_UNKNOWN) {
            continue;
        }
        if (last != NULL && last->last_id == id - 1 &&
            ((action[id] < 0 && action[id] == last->action) ||
             (last->action >= 0 && action[id] == last->action + id - last->first_id))) {
            last->last_id = (uint16_t)id;
            continue;
        }
        t->ranges[t->n_ranges].first_id = (uint16_t)id;
        t->ranges[t->n_ranges].last_id = (uint16_t)id;
        t->ranges[t->n_ranges].action = action[id];
        t->n_ranges++;
    }
}

/* the tables point to each other; every slot has its own codec and timeout entry */
static void wire(struct checker *c)
{
    int32_t slot;
    int32_t at = 0;
    c->rx.tables = &c->tables;
    c->tables.slots = &c->slots;
    for (slot = 0; slot < c->tables.n_slots; slot++) {
        c->slots.codecs[slot] = &c->codecs[slot];
        c->slots.slot_codec[slot] = (uint8_t)slot;
        c->slots.slot_timeout[slot] = (uint8_t)slot;
        c->slots.slot_data[slot] = (uint16_t)at;
        at += signal_bytes(&c->codecs[slot]);
    }
    c->slots.slot_data[slot] = (uint16_t)at;
    c->rx.last_slot = -1;
}

static void random_checker(struct checker *c)
{
    static int16_t action[RX_ID_SPACE];
    int32_t slot;
    int i;
    memset(c, 0, sizeof *c);
    c->tables.n_modules = 1 + (int32_t)(next_u64() % 64u);
    c->tables.max_delta = 1 + (int32_t)(next_u64() % 13u);
    for (i = 0; i < RX_ID_SPACE; i++) {
        action[i] = RX_ACT_UNKNOWN;
    }
    for (i = 0; i < RANDOM_ACTIONS; i++) {
        int can_id = (int)(next_u64() % 0x800u);
        action[can_id] = (int16_t)(-3 + (int)(next_u64() % 3u));
    }
    c->tables.n_slots = 1 + (int32_t)(next_u64() % 8u);
    for (slot = 0; slot < c->tables.n_slots; slot++) {
        int32_t can_id = (int32_t)(next_u64() % 0x800u);
        random_codec(&c->codecs[slot]);
        c->slots.slot_kind[slot] = (uint8_t)(1u + next_u64() % 11u);
        c->slots.slot_module[slot] = (uint8_t)(next_u64() % 65u);
        c->slots.slot_id[slot] = (uint16_t)can_id;
        c->slots.timeouts_us[slot] = 1u + (uint32_t)(next_u64() % 50000u);
        action[can_id] = (int16_t)slot;
    }
    set_ranges(&c->tables, action);
    wire(c);
}

/* the int32_t with the bits of a float32 pattern */
static int32_t bits_as_i32(uint32_t v)
{
    int32_t out;
    memcpy(&out, &v, sizeof out);
    return out;
}

static uint64_t stream(long rounds)
{
    static struct checker c;
    struct rx_checker *rx = &c.rx;
    struct rx_store *store = &c.store;
    int32_t tx_counter[RX_SLOTS_MAX];
    int32_t raw[CODEC_SIGNALS_MAX];
    int32_t dest[CODEC_SIGNALS_MAX];
    uint8_t buf[CODEC_BYTES_MAX];
    uint8_t last_buf[CODEC_BYTES_MAX];
    uint32_t last_id = 0;
    int32_t last_dlc = 0;
    int32_t last_len = 0;
    uint32_t now = UINT32_MAX - 3000000u; /* wraps after 3 s */
    uint64_t sum = 0;
    long r;
    int i;
    random_checker(&c);
    for (i = 0; i < c.tables.n_slots; i++) {
        tx_counter[i] = E2E_COUNTER_MAX;
    }
    memset(last_buf, 0, sizeof last_buf);
    for (r = 0; r < rounds; r++) {
        uint64_t choice = next_u64() % 16u;
        uint32_t can_id;
        int32_t dlc;
        int32_t data_len;
        int32_t slot;
        int32_t code;
        now += (uint32_t)(next_u64() % 5000u);
        if (choice == 15u) {
            now += 50000u + (uint32_t)(next_u64() % 100000u);
        }
        memset(buf, 0, sizeof buf);
        if (choice <= 8u || choice == 15u) {
            const struct frame_codec *f;
            int32_t steps;
            int k;
            uint64_t mutation;
            slot = (int32_t)(next_u64() % (uint64_t)c.tables.n_slots);
            f = &c.codecs[slot];
            steps = next_u64() % 8u == 0u ? 1 + (int32_t)(next_u64() % 14u) : 1;
            tx_counter[slot] = (tx_counter[slot] + steps) % 15;
            memset(raw, 0, sizeof raw);
            for (k = CODEC_HEADER_SIGNALS; k < f->n_signals; k++) {
                uint64_t span = (uint64_t)((int64_t)f->raw_max[k] - f->raw_min[k] + 1);
                int32_t value = (int32_t)(f->raw_min[k] + (int64_t)(next_u64() % span));
                raw[k] = f->is_float[k] ? bits_as_i32(fixed_to_f32(value, f->fw_frac_bits[k])) : value;
            }
            can_id = c.slots.slot_id[slot];
            dlc = f->length;
            frame_codec_pack(f, (int32_t)can_id, raw, buf, tx_counter[slot]);
            data_len = dlc;
            mutation = next_u64() % 10u;
            if (mutation == 0u) {
                uint64_t bit = next_u64() % (uint64_t)(8 * dlc);
                buf[bit >> 3] = (uint8_t)(buf[bit >> 3] ^ (1u << (bit & 7u)));
            } else if (mutation == 1u) {
                dlc = (int32_t)(next_u64() % 17u);
                data_len = CODEC_BYTES_MAX;
            } else if (mutation == 2u) {
                data_len = (int32_t)(next_u64() % (uint64_t)(dlc + 1));
            }
        } else if (choice <= 10u) {
            can_id = last_id;
            dlc = last_dlc;
            data_len = last_len;
            memcpy(buf, last_buf, sizeof buf);
        } else if (choice <= 12u) {
            can_id = (uint32_t)(next_u64() % 0x1000u);
            if (next_u64() % 4u == 0u) {
                can_id |= UINT32_C(1) << 31;
            }
            dlc = (int32_t)(next_u64() % 17u);
            for (i = 0; i < CODEC_BYTES_MAX; i++) {
                buf[i] = (uint8_t)next_u64();
            }
            data_len = CODEC_BYTES_MAX;
        } else {
            slot = (int32_t)(next_u64() % (uint64_t)c.tables.n_slots);
            can_id = c.slots.slot_id[slot];
            dlc = c.codecs[slot].length;
            for (i = 0; i < CODEC_BYTES_MAX; i++) {
                buf[i] = (uint8_t)next_u64();
            }
            protect(buf, dlc, (int32_t)can_id, (int32_t)(next_u64() % 16u));
            data_len = dlc;
        }
        last_id = can_id;
        last_dlc = dlc;
        last_len = data_len;
        memcpy(last_buf, buf, sizeof buf);
        code = rx_checker_receive(rx, store, can_id, dlc, buf, data_len, now);
        sum += (uint64_t)code + rx->accepted + rx->lost + rx_checker_rejected(rx) + (uint64_t)rx->last_slot;
        slot = (int32_t)(next_u64() % (uint64_t)c.tables.n_slots);
        sum += (uint64_t)rx_checker_fresh(rx, store, slot, now) + (uint64_t)rx_checker_age_us(rx, store, slot, now);
        sum += (uint64_t)rx_checker_copy_slot(rx, store, slot, dest) + sum_of(dest, c.codecs[slot].n_signals);
        sum += store->slot_lost[slot] + store->slot_seq[slot] + store->slot_time_us[slot];
        sum += (uint64_t)rx_checker_counter(rx, store, slot) + store->slot_valid[slot];
    }
    return sum;
}

/* --- preemption ------------------------------------------------------------------------- */

#define PREEMPT_PERIOD_US 50
#define PREEMPT_VALUE_SPAN 60000 /* sequence numbers stay within the 17-bit signals */
#define TIP_ID 0x102 /* the frame the "interrupt" receives: ModuleTip_02 */

static struct checker shared; /* written by the "interrupt", read by the "task" */
static struct frame_codec tip; /* a tip frame: three 17-bit signed values */
static volatile sig_atomic_t interrupts;

static void on_alarm(int signo)
{
    int32_t raw[CODEC_SIGNALS_MAX] = {0};
    uint8_t frame[CODEC_BYTES_MAX];
    int32_t n = (int32_t)interrupts + 1;
    int32_t v = n % PREEMPT_VALUE_SPAN;
    (void)signo;
    raw[2] = v;
    raw[3] = -v;
    raw[4] = v + 1;
    frame_codec_pack(&tip, TIP_ID, raw, frame, n % 15);
    if (rx_checker_receive(&shared.rx, &shared.store, (uint32_t)TIP_ID, tip.length, frame, tip.length, (uint32_t)n * 1000u) > 0) {
        interrupts = n;
    }
}

/* 1 if dest (with its counter) is not one frame of on_alarm's: sequence number n gives the
 * values v, -v, v + 1 with v = n % PREEMPT_VALUE_SPAN and the counter n % 15 = v % 15 (the span
 * is a multiple of 15), in the returned counter and in raw[1] */
static int torn(const int32_t *dest, int32_t counter)
{
    int32_t v = dest[2];
    if (counter == 0 && dest[1] == 0 && v == 0 && dest[3] == 0 && dest[4] == 0) {
        return 0; /* nothing received yet */
    }
    return dest[3] != -v || dest[4] != v + 1 || counter != v % 15 || dest[1] != counter;
}

static int preempt(long target)
{
    struct itimerval period;
    struct sigaction action;
    int32_t dest[CODEC_SIGNALS_MAX];
    long overlapped = 0;
    long torn_locked = 0;
    long torn_naive = 0;
    long copies;
    memset(&shared, 0, sizeof shared);
    memset(&tip, 0, sizeof tip);
    tip.length = 8;
    tip.n_signals = 5;
    tip.size[0] = 8;
    tip.raw_max[0] = 255;
    tip.start[1] = 8;
    tip.size[1] = 4;
    tip.raw_max[1] = 14;
    for (copies = 2; copies < 5; copies++) {
        tip.start[copies] = (uint8_t)(12 + 17 * (copies - 2));
        tip.size[copies] = 17;
        tip.is_signed[copies] = 1;
        tip.raw_min[copies] = -65536;
        tip.raw_max[copies] = 65535;
    }
    shared.tables.n_modules = 3;
    shared.tables.max_delta = RX_DEFAULT_MAX_DELTA;
    shared.tables.n_slots = 1;
    shared.tables.n_ranges = 1;
    shared.tables.ranges[0].first_id = TIP_ID; /* every other ID unknown */
    shared.tables.ranges[0].last_id = TIP_ID;
    shared.tables.ranges[0].action = 0;
    shared.codecs[0] = tip;
    shared.slots.slot_kind[0] = 5;
    shared.slots.slot_module[0] = 2;
    shared.slots.slot_id[0] = TIP_ID;
    shared.slots.timeouts_us[0] = 1000000u;
    wire(&shared);
    memset(&action, 0, sizeof action);
    action.sa_handler = on_alarm;
    sigemptyset(&action.sa_mask);
    if (sigaction(SIGALRM, &action, NULL) != 0) {
        return 1;
    }
    period.it_interval.tv_sec = 0;
    period.it_interval.tv_usec = PREEMPT_PERIOD_US;
    period.it_value = period.it_interval;
    if (setitimer(ITIMER_REAL, &period, NULL) != 0) {
        return 1;
    }
    for (copies = 0; interrupts < target; copies++) {
        int32_t counter;
        if (copies % 2 == 0) {
            uint32_t before = *(volatile uint32_t *)&shared.store.slot_seq[0];
            counter = rx_checker_copy_slot(&shared.rx, &shared.store, 0, dest);
            overlapped += *(volatile uint32_t *)&shared.store.slot_seq[0] != before;
            torn_locked += torn(dest, counter);
        } else {
            const volatile uint8_t *src = shared.store.data;
            uint8_t bytes[CODEC_BYTES_MAX];
            volatile long spin;
            int k;
            for (k = 0; k < tip.length; k++) {
                bytes[k] = src[k];
                for (spin = 0; spin < 12; spin++) {
                }
            }
            frame_codec_unpack(&tip, bytes, dest);
            counter = dest[1];
            torn_naive += torn(dest, counter);
        }
    }
    period.it_interval.tv_usec = 0;
    period.it_value.tv_usec = 0;
    setitimer(ITIMER_REAL, &period, NULL);
    printf("%ld %ld %ld %ld\n", (long)interrupts, overlapped, torn_locked, torn_naive);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "preempt") == 0) {
        return preempt(argc > 2 ? strtol(argv[2], NULL, 10) : 20000L);
    }
    printf("%llu\n", (unsigned long long)stream(argc > 1 ? strtol(argv[1], NULL, 10) : 20000L));
    return 0;
}
