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

/* value's low size bits, 1 <= size <= 32 */
static uint32_t low_bits(uint32_t value, int size)
{
    return size < 32 ? value & ((UINT32_C(1) << size) - 1u) : value;
}

/* OR the size low bits of value into buf at bit start (Intel): the first byte's 8 - (start & 7)
 * bits, then whole bytes (the masked value has no bits beyond the field) */
static void put_bits(uint8_t *buf, int start, int size, uint32_t value)
{
    uint8_t *p = buf + (start >> 3);
    int bit = start & 7;
    int left = size - (8 - bit);
    value = low_bits(value, size);
    *p = (uint8_t)(*p | ((value << bit) & 0xFFu));
    value >>= 8 - bit;
    while (left > 0) {
        p++;
        *p = (uint8_t)(*p | (value & 0xFFu));
        value >>= 8;
        left -= 8;
    }
}

/* the size-bit unsigned field of buf at bit start (Intel), 1 <= size <= 32: the first byte's
 * bits from start & 7 up, then whole bytes above them while the field has more bits (got < 32:
 * each shift is defined; bits beyond 32 are the field's none) */
static uint32_t get_bits(const uint8_t *buf, int start, int size)
{
    const uint8_t *p = buf + (start >> 3);
    int got = 8 - (start & 7);
    uint32_t value = (uint32_t)*p >> (start & 7);
    while (got < size) {
        p++;
        value |= (uint32_t)*p << got;
        got += 8;
    }
    return low_bits(value, size);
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

/* saturate (or wrap) the raw value of integer signal k and insert it; 1 if saturated (a
 * wrapped value is its low size bits, which put_bits takes of any value) */
static int put_int(const struct frame_codec *codec, uint8_t *buf, int k, int64_t raw)
{
    int sat = 0;
    if (codec->wraps[k]) {
        /* modulo 2^size: put_bits's mask */
    } else if (raw > codec->raw_max[k]) {
        raw = codec->raw_max[k];
        sat = 1;
    } else if (raw < codec->raw_min[k]) {
        raw = codec->raw_min[k];
        sat = 1;
    }
    put_bits(buf, codec->start[k], codec->size[k], (uint32_t)((uint64_t)raw & 0xFFFFFFFFu));
    return sat;
}

/* round_shift(x, n) for int32 x and 1 <= n <= 31 in 32 bits: floor((x + 2^(n-1)) / 2^n) is
 * floor(x / 2^n) plus bit n - 1 of x */
static int32_t shr_round_i32(int32_t x, int n)
{
    return (x >> n) + ((x >> (n - 1)) & 1);
}

/* sat32(round_shift(raw, -shift)) for int32 raw and -31 <= shift <= 31 in 32 bits (to_fixed's
 * integer signals): a left shift saturated where raw 2^shift passes int32, else exact; a
 * right shift rounded half up */
static int32_t raw_to_fixed(int32_t raw, int shift)
{
    if (shift > 0) {
        if (raw > (INT32_MAX >> shift)) {
            return INT32_MAX;
        }
        if (raw < (INT32_MIN >> shift)) {
            return INT32_MIN;
        }
        return i32_of_bits((uint32_t)raw << shift); /* = raw 2^shift, within int32 */
    }
    if (shift < 0) {
        return shr_round_i32(raw, -shift);
    }
    return raw;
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
            int n = codec->shift[k];
            sat += put_int(codec, buf, k, n > 0 ? shr_round_i32(fx[k], n) : round_shift(fx[k], n));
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
        if (size < 32 && codec->is_signed[k] && !codec->is_float[k] && (v >> (size - 1)) != 0u) {
            v |= ~((UINT32_C(1) << size) - 1u); /* v - 2^size, sign-extended to 32 bits */
        }
        raw[k] = i32_of_bits(v); /* a 32-bit signed field: v - 2^32 where its sign is set */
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
            fx[k] = raw_to_fixed(raw[k], codec->shift[k]);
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
