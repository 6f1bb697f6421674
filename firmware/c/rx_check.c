/* Receive checks: see rx_check.h and firmware/rx_check.py (the reference). */
#include "rx_check.h"

#include <string.h>

#include "e2e.h"

int32_t rx_checker_slot_of(const struct rx_checker *rx, int32_t kind, int32_t module)
{
    const struct rx_tables *t = rx->tables;
    const struct rx_slot_tables *st = t->slots;
    int32_t slot;
    for (slot = 0; slot < t->n_slots; slot++) {
        if (st->slot_kind[t->first + slot] == kind && st->slot_module[t->first + slot] == module) {
            return slot;
        }
    }
    return -1;
}

static int32_t table_action(const struct rx_tables *t, uint32_t can_id)
{
    int32_t lo = 0;
    int32_t hi = t->n_ranges - 1;
    while (lo <= hi) { /* the range holding can_id, if any: they are sorted and disjoint */
        int32_t mid = (lo + hi) / 2;
        const struct rx_range *r = &t->ranges[mid];
        if (can_id < r->first_id) {
            hi = mid - 1;
        } else if (can_id > r->last_id) {
            lo = mid + 1;
        } else if (r->action < 0) {
            return r->action;
        } else {
            return r->action + (int32_t)(can_id - r->first_id);
        }
    }
    return RX_ACT_UNKNOWN;
}

int32_t rx_checker_action(const struct rx_checker *rx, uint32_t can_id)
{
    return table_action(rx->tables, can_id);
}

static int32_t reject(struct rx_checker *rx, int32_t code)
{
    rx->counts[-code] += 1u;
    return code;
}

int32_t rx_checker_receive(struct rx_checker *rx, struct rx_store *store, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us)
{
    const struct rx_tables *t = rx->tables;
    const struct rx_slot_tables *st = t->slots;
    int32_t *scratch = rx->scratch;
    const struct frame_codec *codec;
    volatile uint32_t *seq;
    volatile uint8_t *dest;
    int32_t slot;
    int32_t s;
    int32_t at;
    int32_t n;
    int32_t counter;
    int32_t k;
    if (can_id >= RX_ID_SPACE) {
        return reject(rx, RX_REJ_UNKNOWN_ID);
    }
    slot = rx_checker_action(rx, can_id);
    if (slot < 0) {
        if (slot == RX_ACT_IGNORE) {
            rx->counts[0] += 1u;
            return RX_IGNORED;
        }
        if (slot == RX_ACT_WRONG_SENDER) {
            return reject(rx, RX_REJ_WRONG_SENDER);
        }
        return reject(rx, RX_REJ_UNKNOWN_ID);
    }
    s = t->first + slot;
    codec = st->codecs[st->slot_codec[s]];
    if (dlc != codec->length || data_len < dlc) {
        return reject(rx, RX_REJ_DLC);
    }
    if (!crc_ok(data, dlc, (int32_t)can_id)) {
        return reject(rx, RX_REJ_CRC);
    }
    frame_codec_unpack(codec, data, scratch);
    if (!frame_codec_in_range(codec, scratch)) {
        return reject(rx, RX_REJ_RANGE);
    }
    counter = scratch[1];
    at = st->slot_data[s];
    if (rx_checker_fresh(rx, store, slot, now_us)) {
        int32_t delta = counter - counter_of(&store->data[at]);
        if (delta < 0) {
            delta += RX_COUNTER_MODULUS;
        }
        if (delta == 0) {
            return reject(rx, RX_REJ_REPEATED);
        }
        if (delta > t->max_delta) {
            return reject(rx, RX_REJ_WRONG_SEQUENCE);
        }
        rx->lost += (uint32_t)(delta - 1);
        store->slot_lost[s] += (uint32_t)(delta - 1);
    }
    n = st->slot_data[s + 1] - at;
    seq = &store->slot_seq[s];
    *seq = *seq + 1u; /* odd: the slot is being written */
    dest = &store->data[at];
    for (k = 0; k < n; k++) {
        dest[k] = data[k];
    }
    *(volatile uint32_t *)&store->slot_time_us[s] = now_us;
    *(volatile uint8_t *)&store->slot_valid[s] = 1u;
    *seq = *seq + 1u; /* even: the slot is consistent again */
    rx->accepted += 1u;
    rx->last_slot = slot;
    return st->slot_kind[s];
}

int rx_checker_fresh(const struct rx_checker *rx, const struct rx_store *store, int32_t slot, uint32_t now_us)
{
    const struct rx_slot_tables *st = rx->tables->slots;
    int32_t s = rx->tables->first + slot;
    return store->slot_valid[s] && (uint32_t)(now_us - store->slot_time_us[s]) <= st->timeouts_us[st->slot_timeout[s]];
}

int32_t rx_checker_age_us(const struct rx_checker *rx, const struct rx_store *store, int32_t slot, uint32_t now_us)
{
    int32_t s = rx->tables->first + slot;
    uint32_t age;
    if (!store->slot_valid[s]) {
        return -1;
    }
    age = (uint32_t)(now_us - store->slot_time_us[s]);
    return age > (uint32_t)INT32_MAX ? INT32_MAX : (int32_t)age;
}

uint32_t rx_checker_rejected(const struct rx_checker *rx)
{
    uint32_t total = 0;
    int k;
    for (k = 1; k < RX_N_CODES; k++) {
        total += rx->counts[k];
    }
    return total;
}

int32_t rx_checker_copy_slot(const struct rx_checker *rx, const struct rx_store *store, int32_t slot, int32_t *dest)
{
    const struct rx_slot_tables *st = rx->tables->slots;
    int32_t s = rx->tables->first + slot;
    int32_t at = st->slot_data[s];
    const volatile uint32_t *seq = &store->slot_seq[s];
    const volatile uint8_t *src = &store->data[at];
    uint8_t frame[CODEC_BYTES_MAX];
    uint8_t *end = frame + (st->slot_data[s + 1] - at);
    for (;;) {
        uint32_t begin = *seq;
        if ((begin & 1u) == 0u) {
            const volatile uint8_t *from = src;
            uint8_t *to = frame;
            while (to < end) { /* byte by byte, the pointers stepping (few live registers) */
                *to++ = *from++;
            }
            if (*seq == begin) {
                break;
            }
        }
    }
    frame_codec_unpack(st->codecs[st->slot_codec[s]], frame, dest);
    return dest[1];
}

int32_t rx_checker_counter(const struct rx_checker *rx, const struct rx_store *store, int32_t slot)
{
    const struct rx_slot_tables *st = rx->tables->slots;
    const volatile uint8_t *frame = &store->data[st->slot_data[rx->tables->first + slot]];
    return frame[E2E_COUNTER_BYTE] & E2E_COUNTER_MASK;
}

const struct frame_codec *rx_checker_codec(const struct rx_checker *rx, int32_t slot)
{
    const struct rx_slot_tables *st = rx->tables->slots;
    return st->codecs[st->slot_codec[rx->tables->first + slot]];
}

int32_t rx_checker_slot_id(const struct rx_checker *rx, int32_t slot)
{
    return rx->tables->slots->slot_id[rx->tables->first + slot];
}

int32_t rx_checker_slot_module(const struct rx_checker *rx, int32_t slot)
{
    return rx->tables->slots->slot_module[rx->tables->first + slot];
}

uint32_t rx_checker_timeout_us(const struct rx_checker *rx, int32_t slot)
{
    const struct rx_slot_tables *st = rx->tables->slots;
    return st->timeouts_us[st->slot_timeout[rx->tables->first + slot]];
}

void rx_checker_retable(struct rx_checker *rx, struct rx_store *store, const struct rx_tables *tables)
{
    const struct rx_tables *old = rx->tables;
    const struct rx_slot_tables *os = old->slots;
    const struct rx_slot_tables *ns = tables->slots;
    int32_t up;
    int32_t k;
    /* ascending: the slots (their words, their bytes) that go down; descending: those that
     * go up, and the new slots cleared (every slot above is in place by then, none below
     * reads from there) */
    for (up = 0; up < 2; up++) {
        for (k = 0; k < tables->n_slots; k++) {
            int32_t b = tables->first + (up ? tables->n_slots - 1 - k : k);
            int32_t src = table_action(old, ns->slot_id[b]);
            int32_t a = old->first + src;
            uint8_t *dst = store->data + ns->slot_data[b];
            const uint8_t *from = src < 0 ? dst : store->data + os->slot_data[a];
            int32_t len = ns->slot_data[b + 1] - ns->slot_data[b];
            int32_t i;
            if (src < 0 && up) {
                store->slot_time_us[b] = 0u;
                store->slot_seq[b] = 0u;
                store->slot_lost[b] = 0u;
                store->slot_valid[b] = 0u;
                memset(dst, 0, (size_t)len);
            }
            if (src >= 0 && (up ? b > a : b < a)) {
                store->slot_time_us[b] = store->slot_time_us[a];
                store->slot_seq[b] = store->slot_seq[a];
                store->slot_lost[b] = store->slot_lost[a];
                store->slot_valid[b] = store->slot_valid[a];
            }
            if (up ? dst > from : dst < from) {
                for (i = 0; i < len; i++) { /* each byte read before it is written */
                    int32_t at = up ? len - 1 - i : i;
                    dst[at] = from[at];
                }
            }
        }
    }
    rx->tables = tables;
    rx->last_slot = -1;
}
