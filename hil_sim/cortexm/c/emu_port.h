/* The emulator's port (hil_sim/cortexm): included before every firmware file (-include), as a
 * microcontroller port's header would be. The critical section of firmware/c/port.h becomes
 * a flag that the emulator's interrupt injector reads: while emu_dynamic_masked is 1 a
 * pending 1 kHz interrupt waits, as the NVIC holds a masked timer interrupt pending. */
#ifndef SOFTARM_EMU_PORT_H
#define SOFTARM_EMU_PORT_H

#include <stdint.h>

extern volatile int32_t emu_dynamic_masked;

#define NODE_MASK_DYNAMIC() (emu_dynamic_masked = 1)
#define NODE_UNMASK_DYNAMIC() (emu_dynamic_masked = 0)

#endif
