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
#include "random_codec.h"
#include "stream.h"

static int64_t next_i62(void) { return (int64_t)(next_u64() >> 2) - (INT64_C(1) << 61); }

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
        int32_t can_id;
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
        can_id = (int32_t)(next_u64() % 0x800u);
        random_codec(&c);
        fill(fx, CODEC_SIGNALS_MAX);
        counter = (int32_t)(next_u64() % 16u);
        memset(buf, 0xA5, sizeof buf);
        sum += (uint64_t)frame_codec_encode(&c, can_id, fx, buf, counter) + sum_bytes(buf, CODEC_BYTES_MAX);
        fill(raw, CODEC_SIGNALS_MAX);
        memset(buf, 0xA5, sizeof buf);
        sum += (uint64_t)frame_codec_pack(&c, can_id, raw, buf, counter) + sum_bytes(buf, CODEC_BYTES_MAX);
        for (i = 0; i < CODEC_BYTES_MAX; i++) {
            rnd[i] = (uint8_t)next_u64();
        }
        for (pass = 0; pass < 2; pass++) {
            frame_codec_unpack(&c, pass == 0 ? rnd : buf, out);
            sum += sum_of(out, c.n_signals) + (uint64_t)frame_codec_in_range(&c, out);
            frame_codec_to_fixed(&c, out, fx);
            sum += sum_of(fx, c.n_signals);
        }
        tx.codec = &c;
        tx.can_id = can_id;
        tx.counter = (int32_t)(next_u64() % 15u);
        for (i = 0; i < 4; i++) {
            fill(fx, CODEC_SIGNALS_MAX);
            sum += (uint64_t)tx_frame_encode(&tx, fx);
            fill(raw, CODEC_SIGNALS_MAX);
            sum += (uint64_t)tx_frame_pack(&tx, raw);
            sum += sum_bytes(tx.buf, c.length) + (uint64_t)tx.counter;
        }
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
