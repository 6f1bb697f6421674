/* E2E protection of SoftArm frames: the C99 twin of firmware/e2e.py (CRC-8 SAE J1850 in
 * AUTOSAR E2E profile 1 style, HostCommand's CRC-16/CCITT-FALSE CommandCheck, the alive
 * counter). Integer-only, reentrant; the CRC table is a constant. */
#ifndef SOFTARM_E2E_H
#define SOFTARM_E2E_H

#include <stdint.h>

#define E2E_CRC_BYTE 0
#define E2E_COUNTER_BYTE 1
#define E2E_COUNTER_MASK 0x0F
#define E2E_COUNTER_MAX 14

uint8_t crc8_update(uint8_t reg, const uint8_t *buf, int start, int end);
uint8_t crc8_sae_j1850(const uint8_t *buf, int start, int end);
uint8_t p01_crc(const uint8_t *buf, int length, int32_t data_id);
uint16_t crc16_ccitt_byte(uint16_t reg, int32_t byte);
int32_t command_check(int32_t mode, int32_t strategy, int32_t graph, int32_t modules, int32_t data_id);
int32_t next_counter(int32_t counter);
void protect(uint8_t *buf, int length, int32_t data_id, int32_t counter);
int crc_ok(const uint8_t *buf, int length, int32_t data_id);
int32_t counter_of(const uint8_t *buf);

#endif
