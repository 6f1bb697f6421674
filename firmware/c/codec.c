/* Frame codecs: see codec.h and firmware/codec.py (the reference). */
#include "codec.h"

#include <string.h>

#include "e2e.h"
#include "fixmath.h"

int64_t round_shift(int64_t x, int n)
{
    if (n > 0) {
        return (x + (INT64_C(1) << (n - 1))) >> n;
    }
    return x * (INT64_C(1) << -n); /* a left shift of a negative value is undefined in C */
}

int32_t msb_index(uint32_t x)
{
    int32_t e = 0;
    if (x >= UINT32_C(1) << 16) {
        x >>= 16;
        e += 16;
    }
    if (x >= UINT32_C(1) << 8) {
        x >>= 8;
        e += 8;
    }
    if (x >= UINT32_C(1) << 4) {
        x >>= 4;
        e += 4;
    }
    if (x >= UINT32_C(1) << 2) {
        x >>= 2;
        e += 2;
    }
    if (x >= UINT32_C(1) << 1) {
        e += 1;
    }
    return e;
}

uint32_t fixed_to_f32(int32_t fx, int frac_bits)
{
    uint32_t sign = 0;
    uint32_t mag;
    uint32_t m;
    int32_t e;
    if (fx == 0) {
        return 0;
    }
    mag = (uint32_t)fx;
    if (fx < 0) {
        sign = F32_SIGN;
        mag = 0u - mag; /* |fx|, 2^31 for INT32_MIN */
    }
    e = msb_index(mag);
    if (e > 23) {
        int sh = (int)e - 23;
        uint32_t rem = mag & ((UINT32_C(1) << sh) - 1u);
        uint32_t half = UINT32_C(1) << (sh - 1);
        m = mag >> sh;
        if (rem > half || (rem == half && (m & 1u) == 1u)) {
            m += 1u;
            if (m == UINT32_C(1) << 24) {
                m >>= 1;
                e += 1;
            }
        }
    } else {
        m = mag << (23 - e);
    }
    /* the biased exponent modulo 2^32, as the Python's ints give it modulo 2^32 */
    return sign | (((uint32_t)e - (uint32_t)frac_bits + (uint32_t)F32_EXP_BIAS) << 23) |
           (m & F32_MANT_MASK);
}

int32_t f32_to_fixed(uint32_t bits, int frac_bits)
{
    uint32_t exp = (bits >> 23) & 0xFFu;
    int neg = (bits & F32_SIGN) != 0u;
    int32_t m;
    int sh;
    if (exp == 0xFFu) {
        return neg ? INT32_MIN : INT32_MAX;
    }
    if (exp == 0u) {
        return 0;
    }
    m = (int32_t)((bits & F32_MANT_MASK) | F32_HIDDEN);
    sh = (int)exp - F32_EXP_BIAS - 23 + frac_bits; /* value * 2^frac_bits = m * 2^sh */
    if (sh >= 8) {
        return neg ? INT32_MIN : INT32_MAX;
    }
    if (neg) {
        m = -m;
    }
    if (sh < -26) {
        return 0;
    }
    return (int32_t)round_shift(m, -sh); /* |m| < 2^24 and sh <= 7: within int32 */
}

/* OR the size low bits of value into buf at bit start (Intel) */
static void put_bits(uint8_t *buf, int start, int size, uint32_t value)
{
    int pos = start;
    int left = size;
    while (left > 0) {
        int bit = pos & 7;
        int n = 8 - bit;
        if (n > left) {
            n = left;
        }
        buf[pos >> 3] = (uint8_t)(buf[pos >> 3] | ((value & ((UINT32_C(1) << n) - 1u)) << bit));
        value >>= n;
        pos += n;
        left -= n;
    }
}

/* the size-bit unsigned field of buf at bit start (Intel) */
static uint32_t get_bits(const uint8_t *buf, int start, int size)
{
    int pos = start;
    int got = 0;
    uint32_t value = 0;
    while (got < size) {
        int bit = pos & 7;
        int n = 8 - bit;
        if (n > size - got) {
            n = size - got;
        }
        value |= (((uint32_t)buf[pos >> 3] >> bit) & ((UINT32_C(1) << n) - 1u)) << got;
        pos += n;
        got += n;
    }
    return value;
}

/* the int32_t whose two's complement bits are v (no implementation-defined conversion) */
static int32_t i32_of_bits(uint32_t v)
{
    if (v <= (uint32_t)INT32_MAX) {
        return (int32_t)v;
    }
    return (int32_t)(v - UINT32_C(0x80000000)) + INT32_MIN;
}

static void clear(const struct frame_codec *codec, uint8_t *buf)
{
    memset(buf, 0, (size_t)codec->length);
}

/* saturate (or wrap) the raw value of integer signal k and insert it; 1 if saturated */
static int put_int(const struct frame_codec *codec, uint8_t *buf, int k, int64_t raw)
{
    int sat = 0;
    uint64_t mask = (UINT64_C(1) << codec->size[k]) - 1u;
    if (codec->wraps[k]) {
        raw = (int64_t)((uint64_t)raw & mask);
    } else if (raw > codec->raw_max[k]) {
        raw = codec->raw_max[k];
        sat = 1;
    } else if (raw < codec->raw_min[k]) {
        raw = codec->raw_min[k];
        sat = 1;
    }
    put_bits(buf, codec->start[k], codec->size[k], (uint32_t)((uint64_t)raw & mask));
    return sat;
}

static int put_fixed_as_f32(const struct frame_codec *codec, uint8_t *buf, int k, int32_t fx)
{
    int sat = 0;
    if (fx > codec->raw_max[k]) {
        fx = codec->raw_max[k];
        sat = 1;
    } else if (fx < codec->raw_min[k]) {
        fx = codec->raw_min[k];
        sat = 1;
    }
    put_bits(buf, codec->start[k], 32, fixed_to_f32(fx, codec->fw_frac_bits[k]));
    return sat;
}

int frame_codec_encode(const struct frame_codec *codec, int32_t can_id, const int32_t *fx, uint8_t *buf, int32_t counter)
{
    int sat = 0;
    int k;
    clear(codec, buf);
    for (k = CODEC_HEADER_SIGNALS; k < codec->n_signals; k++) {
        if (codec->is_float[k]) {
            sat += put_fixed_as_f32(codec, buf, k, fx[k]);
        } else {
            sat += put_int(codec, buf, k, round_shift(fx[k], codec->shift[k]));
        }
    }
    protect(buf, codec->length, can_id, counter);
    return sat;
}

int frame_codec_pack(const struct frame_codec *codec, int32_t can_id, const int32_t *raw, uint8_t *buf, int32_t counter)
{
    int sat = 0;
    int k;
    clear(codec, buf);
    for (k = CODEC_HEADER_SIGNALS; k < codec->n_signals; k++) {
        if (codec->is_float[k]) {
            put_bits(buf, codec->start[k], 32, (uint32_t)raw[k]);
        } else {
            sat += put_int(codec, buf, k, raw[k]);
        }
    }
    protect(buf, codec->length, can_id, counter);
    return sat;
}

void frame_codec_unpack(const struct frame_codec *codec, const uint8_t *buf, int32_t *raw)
{
    int k;
    for (k = 0; k < codec->n_signals; k++) {
        int size = codec->size[k];
        uint32_t v = get_bits(buf, codec->start[k], size);
        if (codec->is_signed[k] && !codec->is_float[k] && (v >> (size - 1)) != 0u) {
            raw[k] = (int32_t)((int64_t)v - (INT64_C(1) << size));
        } else {
            raw[k] = i32_of_bits(v);
        }
    }
}

int frame_codec_in_range(const struct frame_codec *codec, const int32_t *raw)
{
    int k;
    for (k = 0; k < codec->n_signals; k++) {
        int32_t v = raw[k];
        if (codec->is_float[k]) {
            v = f32_to_fixed((uint32_t)v, codec->fw_frac_bits[k]);
        }
        if (v < codec->raw_min[k] || v > codec->raw_max[k]) {
            return 0;
        }
    }
    return 1;
}

void frame_codec_to_fixed(const struct frame_codec *codec, const int32_t *raw, int32_t *fx)
{
    int k;
    for (k = 0; k < codec->n_signals; k++) {
        if (codec->is_float[k]) {
            fx[k] = f32_to_fixed((uint32_t)raw[k], codec->fw_frac_bits[k]);
        } else {
            fx[k] = sat32(round_shift(raw[k], -codec->shift[k]));
        }
    }
}

int tx_frame_encode(struct tx_frame *tx, const int32_t *fx)
{
    tx->counter = next_counter(tx->counter);
    return frame_codec_encode(tx->codec, tx->can_id, fx, tx->buf, tx->counter);
}

int tx_frame_pack(struct tx_frame *tx, const int32_t *raw)
{
    tx->counter = next_counter(tx->counter);
    return frame_codec_pack(tx->codec, tx->can_id, raw, tx->buf, tx->counter);
}
