/* The E2E functions of firmware/c/e2e.c on pseudo-random frames, for a build under
 * -fsanitize=address,undefined (tests/test_c_fixmath.py runs every tests/c/sanitize_*.c).
 * Prints a checksum of all results. */
#include <stdio.h>

#include "e2e.h"
#include "stream.h"

int main(void)
{
    uint8_t buf[64];
    uint64_t sum = 0;
    long k;
    int i;
    for (k = 0; k < 200000; k++) {
        int length = 2 + (int)(next_u64() % 63u);
        int32_t data_id = (int32_t)(next_u64() % 0x800u);
        for (i = 0; i < length; i++) {
            buf[i] = (uint8_t)next_u64();
        }
        protect(buf, length, data_id, (int32_t)(next_u64() % 15u));
        sum += (uint64_t)crc_ok(buf, length, data_id) + crc8_sae_j1850(buf, 0, length);
        sum += (uint64_t)counter_of(buf) + (uint64_t)next_counter(counter_of(buf));
        sum += (uint64_t)command_check((int32_t)(next_u64() % 3u), 1, 2, 3, data_id);
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
