/* firmware/c/addressing.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_addressing.py, and tests/test_c_fixmath.py, which
 * runs every tests/c/sanitize_*.c): any overflow, shift out of range or bad access aborts with
 * the sanitizer's report. Four modules (two strapped), each with its own clock and chain
 * input; each round picks one, advances its clock by 0..24 ms, toggles its chain input one
 * time in 32, then either steps it (two in five) or hands it a frame: AddrGrant, AddrClaim or
 * another ID, its own serial or any, an address around its own, any verdict, a reason one time
 * in four, any counter, a wrong data ID, DLC or short buffer now and then; a restart one round
 * in 1000. Prints a checksum of every return value, every frame sent and every state (modulo
 * 2^64); tests/test_c_addressing.py draws the same stream in Python and checks that the
 * Python firmware gives the same sum. The first argument is the number of rounds (default
 * 100000). */
#include <stdio.h>
#include <stdlib.h>

#include "addressing.h"
#include "e2e.h"
#include "stream.h"

#define MODULES 4

static const int64_t SERIALS[MODULES] = {1, 0x15A5A5A5, ADDR_SERIAL_MAX, 77};
static const int32_t STRAPS[MODULES] = {1, 0, 0, 1};

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 100000L;
    long k;
    uint64_t sum = 0;
    int64_t st[MODULES][ADDR_STATE_LEN];
    int64_t now[MODULES] = {0};
    int32_t chain[MODULES] = {0};
    uint8_t buf[ADDR_LENGTH];
    uint8_t data[ADDR_LENGTH];
    int32_t m;
    int32_t i;
    for (m = 0; m < MODULES; m++) {
        addr_init(st[m], SERIALS[m], STRAPS[m]);
    }
    for (k = 0; k < rounds; k++) {
        int32_t ret;
        m = (int32_t)(next_u64() % MODULES);
        now[m] += (int64_t)(next_u64() % 25u);
        if (next_u64() % 32u == 0u) {
            chain[m] ^= 1;
        }
        if (next_u64() % 5u < 2u) {
            ret = addr_step(st[m], now[m], chain[m], buf);
            sum += (uint64_t)(int64_t)ret;
            if (ret != 0) {
                for (i = 0; i < ADDR_LENGTH; i++) {
                    sum += buf[i];
                }
            }
        } else {
            uint64_t pick = next_u64() % 4u;
            int32_t can_id = pick == 1u ? ADDR_ID_CLAIM : (pick == 3u ? 0x101 : ADDR_ID_GRANT);
            int64_t base = st[m][ADDR_S_ADDRESS] != 0 ? st[m][ADDR_S_ADDRESS]
                           : (st[m][ADDR_S_OFFER] != 0 ? st[m][ADDR_S_OFFER] : 1);
            int64_t serial = next_u64() % 5u < 2u ? st[m][ADDR_S_SERIAL]
                             : (int64_t)(next_u64() & ADDR_SERIAL_MAX);
            int64_t address = base + (int64_t)(next_u64() % 5u) - 1;
            uint64_t verdict = next_u64() % 4u;
            uint64_t reason = next_u64() % 4u == 0u ? next_u64() % 8u : 0u;
            int32_t counter = (int32_t)(next_u64() % 16u);
            int32_t dlc = ADDR_LENGTH;
            int32_t len = ADDR_LENGTH;
            uint64_t word;
            if (verdict == ADDR_OPEN && next_u64() % 2u == 0u) {
                serial = 0;
            }
            word = ((uint64_t)serial << ADDR_SERIAL_BIT) | (((uint64_t)address & 0x7Fu) << ADDR_ADDRESS_BIT)
                   | (verdict << ADDR_VERDICT_BIT) | (reason << ADDR_REASON_BIT);
            for (i = 0; i < ADDR_LENGTH; i++) {
                data[i] = (uint8_t)(word >> (8 * i));
            }
            protect(data, ADDR_LENGTH, next_u64() % 32u == 0u ? can_id ^ 1 : can_id, counter);
            if (next_u64() % 32u == 0u) {
                dlc = (int32_t)(next_u64() % 16u);
            }
            if (next_u64() % 64u == 0u) {
                len = (int32_t)(next_u64() % 9u);
            }
            ret = addr_receive(st[m], can_id, dlc, data, len, now[m], chain[m]);
            sum += (uint64_t)(int64_t)ret;
        }
        for (i = 0; i < ADDR_STATE_LEN; i++) {
            sum += (uint64_t)st[m][i];
        }
        if (next_u64() % 1000u == 0u) {
            addr_init(st[m], SERIALS[m], STRAPS[m]);
        }
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
