/* The frame kinds, node states and limits of firmware/frames.py in C (the frame tables
 * themselves reach the firmware as data: firmware/c/codec.h, firmware/c/rx_check.h). */
#ifndef SOFTARM_FRAMES_H
#define SOFTARM_FRAMES_H

#define MAX_MODULES 64
#define KINEMATIC_PERIOD_MS 10
#define DYNAMIC_PERIOD_MS 1
#define STATUS_PERIOD_MS 100
#define HOST_PERIOD_MS 100
#define CLASSIC_LENGTH 8
#define FD_TIP_LENGTH 16
#define COUNTER_MAX 14
#define E2E_HEADER_SIGNALS 2

#define KIND_HOST_COMMAND 1
#define KIND_HOST_TARGET 2
#define KIND_TRACKER_POSITION 3
#define KIND_TRACKER_ORIENTATION 4
#define KIND_MODULE_TIP 5
#define KIND_FORMATION_REF 6
#define KIND_MODULE_STATUS 7
#define KIND_HIL_PRESSURE_CMD 8
#define KIND_HIL_TIP_POSITION 9
#define KIND_HIL_TIP_ORIENTATION 10
#define KIND_HIL_GRAVITY 11
#define KIND_COUNT 12

#define ID_HOST_COMMAND 0x010
#define ID_HOST_TARGET 0x011
#define ID_TRACKER_POSITION 0x020
#define ID_TRACKER_ORIENTATION 0x021
#define ID_BASE_MODULE_TIP 0x100
#define ID_BASE_FORMATION_REF 0x200
#define ID_BASE_MODULE_STATUS 0x700
#define ID_BASE_HIL_PRESSURE_CMD 0x100
#define ID_BASE_HIL_TIP_POSITION 0x200
#define ID_BASE_HIL_TIP_ORIENTATION 0x300
#define ID_BASE_HIL_GRAVITY 0x400

#define STATE_INIT 0
#define STATE_STOPPED 1
#define STATE_RUNNING 2
#define STATE_HOLD 3
#define STATE_FAULT 4

#endif
