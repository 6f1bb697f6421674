/* Every function of firmware/c/codec.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_codec.py, and tests/test_c_fixmath.py, which runs
 * every tests/c/sanitize_*.c): any overflow, shift out of range or bad access aborts with the
 * sanitizer's report. The primitives on their whole domains; the frame functions on random
 * frame layouts (random_codec: the E2E header, then signals of every kind, size, range and
 * shift in 2..16 bytes), each buffer prefilled with 0xA5 so that a write beyond the frame
 * shows in the sum. Prints a checksum of all results (modulo 2^64); tests/test_c_codec.py
 * draws the same stream in Python and checks that the Python firmware gives the same sum.
 * The first argument is the number of rounds (default 20000). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "codec.h"
#include "stream.h"

static int64_t next_i62(void) { return (int64_t)(next_u64() >> 2) - (INT64_C(1) << 61); }

static void random_codec(struct frame_codec *c, int32_t can_id)
{
    int pos = 12;
    int k = CODEC_HEADER_SIGNALS;
    memset(c, 0, sizeof *c);
    c->can_id = can_id;
    c->length = 2 + (int32_t)(next_u64() % 15u);
    c->size[0] = 8;
    c->raw_max[0] = 255;
    c->start[1] = 8;
    c->size[1] = 4;
    c->raw_max[1] = 14;
    while (k < CODEC_SIGNALS_MAX && pos < 8 * c->length) {
        int room = 8 * c->length - pos;
        int size;
        int32_t lo;
        int32_t hi;
        if (room >= 32 && next_u64() % 4u == 0u) {
            size = 32;
            c->is_signed[k] = 1;
            c->is_float[k] = 1;
            c->fw_frac_bits[k] = (uint8_t)(next_u64() % 31u);
            lo = next_value();
            hi = next_value();
        } else {
            int top;
            int64_t first;
            int64_t last;
            uint64_t span;
            size = 1 + (int)(next_u64() % (uint64_t)(room < 32 ? room : 32));
            c->is_signed[k] = (uint8_t)(next_u64() % 2u);
            if (!c->is_signed[k] && size == 32) {
                size = 31;
            }
            c->wraps[k] = (uint8_t)(next_u64() % 5u == 0u);
            top = (c->is_signed[k] ? 32 : 31) - size;
            c->shift[k] = (int8_t)(-8 + (int)(next_u64() % (uint64_t)(top + 9)));
            first = c->is_signed[k] ? -(INT64_C(1) << (size - 1)) : 0;
            last = c->is_signed[k] ? (INT64_C(1) << (size - 1)) - 1 : (INT64_C(1) << size) - 1;
            span = (uint64_t)(last - first + 1);
            lo = (int32_t)(first + (int64_t)(next_u64() % span));
            hi = (int32_t)(first + (int64_t)(next_u64() % span));
            if (next_u64() % 4u == 0u) {
                lo = (int32_t)first;
                hi = (int32_t)last;
            }
        }
        c->start[k] = (uint8_t)pos;
        c->size[k] = (uint8_t)size;
        c->raw_min[k] = lo < hi ? lo : hi;
        c->raw_max[k] = lo < hi ? hi : lo;
        pos += size + (int)(next_u64() % 3u);
        k++;
    }
    c->n_signals = k;
}

static uint64_t sum_bytes(const uint8_t *buf, int n)
{
    uint64_t sum = 0;
    int i;
    for (i = 0; i < n; i++) {
        sum += buf[i];
    }
    return sum;
}

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 20000L;
    long r;
    uint64_t sum = 0;
    struct frame_codec c;
    struct tx_frame tx;
    int32_t fx[CODEC_SIGNALS_MAX];
    int32_t raw[CODEC_SIGNALS_MAX];
    int32_t out[CODEC_SIGNALS_MAX];
    uint8_t buf[CODEC_BYTES_MAX];
    uint8_t rnd[CODEC_BYTES_MAX];
    for (r = 0; r < rounds; r++) {
        int n = -31 + (int)(next_u64() % 94u);
        int64_t x = n > 0 ? next_i62() : (int64_t)next_value();
        uint32_t u;
        int32_t v;
        int32_t counter;
        int i;
        int pass;
        sum += (uint64_t)round_shift(x, n);
        u = (uint32_t)next_u64();
        u >>= next_u64() % 32u;
        sum += (uint64_t)msb_index(u);
        v = next_value();
        sum += fixed_to_f32(v, (int)(next_u64() % 127u));
        u = (uint32_t)next_u64();
        sum += (uint64_t)f32_to_fixed(u, (int)(next_u64() % 64u) - 16);
        random_codec(&c, (int32_t)(next_u64() % 0x800u));
        fill(fx, CODEC_SIGNALS_MAX);
        counter = (int32_t)(next_u64() % 16u);
        memset(buf, 0xA5, sizeof buf);
        sum += (uint64_t)frame_codec_encode(&c, fx, buf, counter) + sum_bytes(buf, CODEC_BYTES_MAX);
        fill(raw, CODEC_SIGNALS_MAX);
        memset(buf, 0xA5, sizeof buf);
        sum += (uint64_t)frame_codec_pack(&c, raw, buf, counter) + sum_bytes(buf, CODEC_BYTES_MAX);
        for (i = 0; i < CODEC_BYTES_MAX; i++) {
            rnd[i] = (uint8_t)next_u64();
        }
        for (pass = 0; pass < 2; pass++) {
            frame_codec_unpack(&c, pass == 0 ? rnd : buf, out);
            sum += sum_of(out, c.n_signals) + (uint64_t)frame_codec_in_range(&c, out);
            frame_codec_to_fixed(&c, out, fx);
            sum += sum_of(fx, c.n_signals);
        }
        tx.codec = c;
        tx.can_id = c.can_id;
        tx.length = c.length;
        tx.counter = (int32_t)(next_u64() % 15u);
        for (i = 0; i < 4; i++) {
            fill(fx, CODEC_SIGNALS_MAX);
            sum += (uint64_t)tx_frame_encode(&tx, fx);
            fill(raw, CODEC_SIGNALS_MAX);
            sum += (uint64_t)tx_frame_pack(&tx, raw);
            sum += sum_bytes(tx.buf, tx.length) + (uint64_t)tx.counter;
        }
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
