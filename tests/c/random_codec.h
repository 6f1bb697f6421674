/* random_codec(): a random frame layout for the codec and receive-check sanitizer drivers
 * (tests/c/sanitize_codec.c, tests/c/sanitize_rx_check.c): the E2E header, then signals of
 * every kind, size, range and shift in 2..16 bytes, drawn from tests/c/stream.h's stream
 * (tests/test_c_codec.py's random_codec draws the same in Python). */
#ifndef SOFTARM_TEST_RANDOM_CODEC_H
#define SOFTARM_TEST_RANDOM_CODEC_H

#include <string.h>

#include "codec.h"
#include "stream.h"

static void random_codec(struct frame_codec *c)
{
    int pos = 12;
    int k = CODEC_HEADER_SIGNALS;
    memset(c, 0, sizeof *c);
    c->length = (uint8_t)(2u + next_u64() % 15u);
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
    c->n_signals = (uint8_t)k;
}

#endif
