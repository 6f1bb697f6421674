/* Chain addressing of one module: see addressing.h and firmware/addressing.py (the
 * reference); every function below is the Python function of the same name. */
#include "addressing.h"

#include "e2e.h"

#define SERIAL_MASK 0x3FFFFFFFu
#define ADDRESS_MASK 0x7Fu
#define VERDICT_MASK 0x3u
#define REASON_MASK 0x7u

int32_t addr_init(int64_t *st, int64_t serial, int32_t strap)
{
    int32_t k;
    if (serial < 1 || serial > (int64_t)ADDR_SERIAL_MAX || (strap != 0 && strap != 1)) {
        return -1;
    }
    for (k = 0; k < ADDR_STATE_LEN; k++) {
        st[k] = 0;
    }
    st[ADDR_S_SERIAL] = serial;
    st[ADDR_S_STRAP] = strap;
    st[ADDR_S_COUNTER_GRANT] = E2E_COUNTER_MAX; /* the first frame sent has counter 0 */
    st[ADDR_S_COUNTER_CLAIM] = E2E_COUNTER_MAX;
    return 0;
}

static uint64_t word_of(const uint8_t *data)
{
    uint64_t w = 0;
    int32_t k;
    for (k = ADDR_LENGTH - 1; k >= 0; k--) {
        w = (w << 8) | data[k];
    }
    return w;
}

static int32_t emit(int64_t *st, uint8_t *buf, int32_t can_id, uint64_t payload, int32_t counter_index)
{
    int32_t k;
    int32_t counter;
    for (k = 0; k < ADDR_LENGTH; k++) {
        buf[k] = (uint8_t)((payload >> (8 * k)) & 0xFFu);
    }
    counter = next_counter((int32_t)st[counter_index]);
    st[counter_index] = counter;
    protect(buf, ADDR_LENGTH, can_id, counter);
    return can_id;
}

static int32_t grant(int64_t *st, uint8_t *buf, int64_t verdict, int64_t address, int64_t serial, int64_t reason)
{
    st[ADDR_S_N_GRANTS] += 1;
    return emit(st, buf, ADDR_ID_GRANT,
                ((uint64_t)serial << ADDR_SERIAL_BIT) | ((uint64_t)address << ADDR_ADDRESS_BIT)
                    | ((uint64_t)verdict << ADDR_VERDICT_BIT) | ((uint64_t)reason << ADDR_REASON_BIT),
                ADDR_S_COUNTER_GRANT);
}

static void reject(int64_t *st, int64_t address, int64_t serial, int64_t reason, int32_t counter)
{
    st[counter] += 1;
    st[ADDR_S_REJ_PENDING] = 1;
    st[ADDR_S_REJ_ADDR] = address;
    st[ADDR_S_REJ_SERIAL] = serial;
    st[ADDR_S_REJ_REASON] = reason;
}

static void lose(int64_t *st)
{
    st[ADDR_S_N_LOST] += 1;
    st[ADDR_S_OFFER] = 0;
    st[ADDR_S_PHASE] = st[ADDR_S_STRAP] ? ADDR_PH_FAULT : ADDR_PH_WAIT;
}

static void take(int64_t *st, int64_t address, int64_t now_ms)
{
    st[ADDR_S_PHASE] = ADDR_PH_HELD;
    st[ADDR_S_ADDRESS] = address;
    st[ADDR_S_OFFER] = 0;
    st[ADDR_S_HELD_MS] = now_ms;
    st[ADDR_S_CHAIN_OUT] = address < ADDR_MAX ? 1 : 0;
    st[ADDR_S_NEXT_TX] = now_ms;
    st[ADDR_S_TX_COUNT] = 0;
}

static void on_claim(int64_t *st, int64_t address, int64_t serial, int64_t now_ms)
{
    int64_t phase = st[ADDR_S_PHASE];
    int64_t own;
    int64_t succ;
    int64_t cand;
    if (phase == ADDR_PH_CLAIM && address == 1 && st[ADDR_S_OFFER] == 1 && serial != st[ADDR_S_SERIAL]) {
        /* the base arbitrates address 1 itself (no module before it) */
        if (serial < st[ADDR_S_SERIAL]) {
            lose(st);
        } else {
            reject(st, address, serial, ADDR_REASON_COLLISION, ADDR_S_N_COLLISION);
        }
        return;
    }
    if (phase != ADDR_PH_HELD) {
        return;
    }
    own = st[ADDR_S_ADDRESS];
    if (address == own) {
        reject(st, address, serial, ADDR_REASON_TAKEN, ADDR_S_N_TAKEN);
    } else if (address == own + 1) {
        succ = st[ADDR_S_SUCC];
        if (succ != 0) {
            if (serial == succ) {
                st[ADDR_S_GRANT_PENDING] = 1; /* its confirmation was lost: confirm again */
            }
            return; /* any other serial: the successor itself rejects it (TAKEN) */
        }
        cand = st[ADDR_S_CAND];
        if (cand == 0) {
            st[ADDR_S_CAND] = serial;
            st[ADDR_S_CAND_MS] = now_ms;
        } else if (serial < cand) {
            st[ADDR_S_CAND] = serial;
            reject(st, address, cand, ADDR_REASON_COLLISION, ADDR_S_N_COLLISION);
        } else if (serial > cand) {
            reject(st, address, serial, ADDR_REASON_COLLISION, ADDR_S_N_COLLISION);
        }
    } else if (address > own + 1 && st[ADDR_S_SUCC] == 0) {
        reject(st, address, serial, ADDR_REASON_NOT_ENABLED, ADDR_S_N_NOT_ENABLED);
    }
}

static void on_grant(int64_t *st, int64_t verdict, int64_t address, int64_t serial, int64_t now_ms, int32_t chain_in)
{
    int64_t phase = st[ADDR_S_PHASE];
    if (verdict == ADDR_OPEN) {
        if ((phase == ADDR_PH_WAIT || phase == ADDR_PH_CLAIM) && chain_in != 0 && st[ADDR_S_STRAP] == 0) {
            if (phase == ADDR_PH_CLAIM && address != st[ADDR_S_OFFER]) {
                st[ADDR_S_NEXT_TX] = now_ms; /* the chain's end moved on: claim the new offer now */
            }
            st[ADDR_S_OFFER] = address;
        }
        return;
    }
    if (phase != ADDR_PH_CLAIM || address != st[ADDR_S_OFFER]) {
        return;
    }
    if (serial == st[ADDR_S_SERIAL]) {
        if (verdict == ADDR_GRANTED) {
            take(st, address, now_ms);
        } else {
            lose(st);
        }
    } else if (verdict == ADDR_GRANTED) {
        lose(st); /* the address went to another serial */
    }
}

int32_t addr_receive(int64_t *st, int32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, int64_t now_ms, int32_t chain_in)
{
    uint64_t w;
    int64_t serial;
    int64_t address;
    int64_t verdict;
    int64_t reason;
    int32_t bad;
    if (can_id != ADDR_ID_GRANT && can_id != ADDR_ID_CLAIM) {
        return ADDR_NOT_ADDRESSING;
    }
    if (dlc != ADDR_LENGTH || data_len < ADDR_LENGTH) {
        st[ADDR_S_N_FRAME] += 1;
        return ADDR_REJ_DLC;
    }
    if (!crc_ok(data, ADDR_LENGTH, can_id)) {
        st[ADDR_S_N_FRAME] += 1;
        return ADDR_REJ_CRC;
    }
    w = word_of(data);
    serial = (int64_t)((w >> ADDR_SERIAL_BIT) & SERIAL_MASK);
    address = (int64_t)((w >> ADDR_ADDRESS_BIT) & ADDRESS_MASK);
    verdict = (int64_t)((w >> ADDR_VERDICT_BIT) & VERDICT_MASK);
    reason = (int64_t)((w >> ADDR_REASON_BIT) & REASON_MASK);
    bad = counter_of(data) > E2E_COUNTER_MAX || address < 1 || address > ADDR_MAX;
    if (can_id == ADDR_ID_CLAIM) {
        bad = bad || serial == 0;
    } else if (verdict == ADDR_OPEN) {
        bad = bad || serial != 0 || reason != ADDR_REASON_NONE;
    } else if (verdict == ADDR_GRANTED) {
        bad = bad || serial == 0 || reason != ADDR_REASON_NONE;
    } else if (verdict == ADDR_REJECTED) {
        bad = bad || serial == 0 || reason < ADDR_REASON_TAKEN || reason > ADDR_REASON_COLLISION;
    } else {
        bad = 1;
    }
    if (bad) {
        st[ADDR_S_N_FRAME] += 1;
        return ADDR_REJ_RANGE;
    }
    if (can_id == ADDR_ID_CLAIM) {
        on_claim(st, address, serial, now_ms);
        return ADDR_KIND_CLAIM;
    }
    on_grant(st, verdict, address, serial, now_ms, chain_in);
    return ADDR_KIND_GRANT;
}

int32_t addr_step(int64_t *st, int64_t now_ms, int32_t chain_in, uint8_t *buf)
{
    int64_t phase = st[ADDR_S_PHASE];
    if (phase == ADDR_PH_WAIT) {
        if (st[ADDR_S_STRAP]) {
            st[ADDR_S_OFFER] = 1;
        }
        if (st[ADDR_S_OFFER] != 0 && (chain_in != 0 || st[ADDR_S_STRAP] != 0)) {
            st[ADDR_S_PHASE] = ADDR_PH_CLAIM;
            st[ADDR_S_NEXT_TX] = now_ms;
            st[ADDR_S_TX_COUNT] = 0;
        }
    } else if (phase == ADDR_PH_CLAIM) {
        if (st[ADDR_S_STRAP] == 0 && chain_in == 0) {
            st[ADDR_S_PHASE] = ADDR_PH_WAIT; /* the module before it went away */
            st[ADDR_S_OFFER] = 0;
        } else if (st[ADDR_S_STRAP] != 0 && st[ADDR_S_TX_COUNT] >= ADDR_BASE_CLAIMS
                   && now_ms - st[ADDR_S_LAST_TX] >= ADDR_ARB_MS) {
            take(st, 1, now_ms);
        }
    } else if (phase == ADDR_PH_HELD) {
        if (st[ADDR_S_SUCC] == 0 && st[ADDR_S_CAND] != 0 && now_ms - st[ADDR_S_CAND_MS] >= ADDR_ARB_MS) {
            st[ADDR_S_SUCC] = st[ADDR_S_CAND];
            st[ADDR_S_CAND] = 0;
            st[ADDR_S_GRANT_PENDING] = 1;
        }
    }
    phase = st[ADDR_S_PHASE];
    if (st[ADDR_S_GRANT_PENDING]) {
        st[ADDR_S_GRANT_PENDING] = 0;
        return grant(st, buf, ADDR_GRANTED, st[ADDR_S_ADDRESS] + 1, st[ADDR_S_SUCC], ADDR_REASON_NONE);
    }
    if (st[ADDR_S_REJ_PENDING]) {
        st[ADDR_S_REJ_PENDING] = 0;
        return grant(st, buf, ADDR_REJECTED, st[ADDR_S_REJ_ADDR], st[ADDR_S_REJ_SERIAL], st[ADDR_S_REJ_REASON]);
    }
    if (phase == ADDR_PH_CLAIM && now_ms - st[ADDR_S_NEXT_TX] >= 0) {
        st[ADDR_S_TX_COUNT] += 1;
        st[ADDR_S_LAST_TX] = now_ms;
        st[ADDR_S_NEXT_TX] = now_ms + ADDR_PERIOD_MS;
        st[ADDR_S_N_CLAIMS] += 1;
        return emit(st, buf, ADDR_ID_CLAIM,
                    ((uint64_t)st[ADDR_S_SERIAL] << ADDR_SERIAL_BIT) | ((uint64_t)st[ADDR_S_OFFER] << ADDR_ADDRESS_BIT),
                    ADDR_S_COUNTER_CLAIM);
    }
    if (phase == ADDR_PH_HELD && st[ADDR_S_CHAIN_OUT] != 0 && st[ADDR_S_SUCC] == 0 && st[ADDR_S_CAND] == 0
        && now_ms - st[ADDR_S_NEXT_TX] >= 0) {
        st[ADDR_S_TX_COUNT] += 1;
        st[ADDR_S_NEXT_TX] = now_ms + (st[ADDR_S_TX_COUNT] < ADDR_INVITE_FAST ? ADDR_PERIOD_MS : ADDR_INVITE_SLOW_MS);
        return grant(st, buf, ADDR_OPEN, st[ADDR_S_ADDRESS] + 1, 0, ADDR_REASON_NONE);
    }
    return 0;
}
