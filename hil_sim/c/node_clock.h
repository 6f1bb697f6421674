/* The simulated nodes' clocks in C (hil_sim/clock.py's NodeClock.to_local, exactly): what the
 * closed loop's C paths (arm_fanout.c, hil_link.c) hand the firmware as its now_us. Part of the
 * simulator, not of the firmware: built into the host extension only (hil_sim/cfirmware.py). */
#ifndef SOFTARM_NODE_CLOCK_H
#define SOFTARM_NODE_CLOCK_H

#include <stdint.h>

/* a node clock's reading [ns] at global time now_ns [ns]: floor of (now_ns - offset_ns)
 * (10^9 + drift_ppb) / 10^9, exact for |drift_ppb| < 10^8 and any int64 span */
int64_t node_clock_local_ns(int64_t now_ns, int64_t offset_ns, int64_t drift_ppb);

/* that reading's microsecond modulo 2^32 (floor of local_ns / 1000): the firmware's now_us */
uint32_t node_clock_us(int64_t now_ns, int64_t offset_ns, int64_t drift_ppb);

#endif
