/* Receive checks: see rx_check.h and firmware/rx_check.py (the reference). */
#include "rx_check.h"

#include "e2e.h"

int32_t rx_checker_slot_of(const struct rx_checker *rx, int32_t kind, int32_t module)
{
    int32_t slot;
    for (slot = 0; slot < rx->n_slots; slot++) {
        if (rx->slot_kind[slot] == kind && rx->slot_module[slot] == module) {
            return slot;
        }
    }
    return -1;
}

static int32_t reject(struct rx_checker *rx, int32_t code)
{
    rx->counts[-code] += 1u;
    return code;
}

int32_t rx_checker_receive(struct rx_checker *rx, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us)
{
    int32_t scratch[CODEC_SIGNALS_MAX];
    const struct frame_codec *codec;
    volatile uint32_t *seq;
    volatile int32_t *dest;
    int32_t slot;
    int32_t counter;
    int k;
    if (can_id >= RX_ID_SPACE) {
        return reject(rx, RX_REJ_UNKNOWN_ID);
    }
    slot = rx->id_action[can_id];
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
    codec = &rx->codecs[slot];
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
    if (rx_checker_fresh(rx, slot, now_us)) {
        int32_t delta = counter - rx->slot_counter[slot];
        if (delta < 0) {
            delta += RX_COUNTER_MODULUS;
        }
        if (delta == 0) {
            return reject(rx, RX_REJ_REPEATED);
        }
        if (delta > rx->max_delta) {
            return reject(rx, RX_REJ_WRONG_SEQUENCE);
        }
        rx->lost += (uint32_t)(delta - 1);
        rx->slot_lost[slot] += (uint32_t)(delta - 1);
    }
    seq = &rx->slot_seq[slot];
    *seq = *seq + 1u; /* odd: the slot is being written */
    dest = rx->raw[slot];
    for (k = 0; k < codec->n_signals; k++) {
        dest[k] = scratch[k];
    }
    *(volatile int32_t *)&rx->slot_counter[slot] = counter;
    *(volatile uint32_t *)&rx->slot_time_us[slot] = now_us;
    *(volatile uint8_t *)&rx->slot_valid[slot] = 1u;
    *seq = *seq + 1u; /* even: the slot is consistent again */
    rx->accepted += 1u;
    rx->last_slot = slot;
    return rx->slot_kind[slot];
}

int rx_checker_fresh(const struct rx_checker *rx, int32_t slot, uint32_t now_us)
{
    return rx->slot_valid[slot] && (uint32_t)(now_us - rx->slot_time_us[slot]) <= rx->slot_timeout_us[slot];
}

int32_t rx_checker_age_us(const struct rx_checker *rx, int32_t slot, uint32_t now_us)
{
    uint32_t age;
    if (!rx->slot_valid[slot]) {
        return -1;
    }
    age = (uint32_t)(now_us - rx->slot_time_us[slot]);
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

int32_t rx_checker_copy_slot(const struct rx_checker *rx, int32_t slot, int32_t *dest)
{
    const volatile uint32_t *seq = &rx->slot_seq[slot];
    const volatile int32_t *src = rx->raw[slot];
    int32_t n = rx->codecs[slot].n_signals;
    for (;;) {
        uint32_t begin = *seq;
        if ((begin & 1u) == 0u) {
            int32_t counter;
            int32_t k;
            for (k = 0; k < n; k++) {
                dest[k] = src[k];
            }
            counter = *(const volatile int32_t *)&rx->slot_counter[slot];
            if (*seq == begin) {
                return counter;
            }
        }
    }
}
