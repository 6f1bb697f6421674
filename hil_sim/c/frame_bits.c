/* The exact bit length of a classic CAN frame: see frame_bits.h. */
#include "frame_bits.h"

#define FRAME_BITS_MAX 120 /* SOF .. CRC of an extended frame with 8 bytes: 118 */
#define CRC15_POLY 0x4599u
#define STUFF_RUN 5

/* the `width` low bits of value, MSB first, appended to bits[*at ..] */
static void put_bits(uint8_t *bits, int32_t *at, uint32_t value, int32_t width)
{
    int32_t k;
    for (k = width - 1; k >= 0; k--) {
        bits[(*at)++] = (uint8_t)((value >> k) & 1u);
    }
}

int32_t frame_bits_classic(uint32_t can_id, int32_t extended, int32_t remote, int32_t dlc_code,
                           const uint8_t *data, int32_t data_len, int32_t *stuff_bits)
{
    uint8_t bits[FRAME_BITS_MAX];
    int32_t n = 0;
    int32_t k;
    uint32_t crc = 0;
    int32_t last;
    int32_t run;
    int32_t stuffed = 0;
    put_bits(bits, &n, 0u, 1); /* SOF */
    if (extended) {
        put_bits(bits, &n, can_id >> 18, 11);
        put_bits(bits, &n, 3u, 2); /* SRR, IDE */
        put_bits(bits, &n, can_id & 0x3FFFFu, 18);
        put_bits(bits, &n, (uint32_t)remote, 1);
        put_bits(bits, &n, 0u, 2); /* r1, r0 */
    } else {
        put_bits(bits, &n, can_id, 11);
        put_bits(bits, &n, (uint32_t)remote, 1);
        put_bits(bits, &n, 0u, 2); /* IDE, r0 */
    }
    put_bits(bits, &n, (uint32_t)dlc_code, 4);
    for (k = 0; k < data_len; k++) {
        put_bits(bits, &n, data[k], 8);
    }
    for (k = 0; k < n; k++) { /* CRC-15 of SOF .. data, MSB first, init 0 */
        uint32_t feedback = bits[k] ^ ((crc >> 14) & 1u);
        crc = (crc << 1) & 0x7FFFu;
        if (feedback) {
            crc ^= CRC15_POLY;
        }
    }
    put_bits(bits, &n, crc, 15);
    last = bits[0];
    run = 1;
    for (k = 1; k < n; k++) { /* a stuff bit after five equal bits, itself counting in runs */
        if (bits[k] == last) {
            run += 1;
        } else {
            last = bits[k];
            run = 1;
        }
        if (run == STUFF_RUN) {
            stuffed += 1;
            last = 1 - last;
            run = 1;
        }
    }
    *stuff_bits = stuffed;
    return n + stuffed + FRAME_BITS_TAIL;
}
