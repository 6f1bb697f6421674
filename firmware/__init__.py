"""Firmware of ONE SoftArm module: fixed-point, allocation-free, standard library only.

Every module in this package is written as C-like Python so that it ports line by line to C
on a Cortex-M0+/M4: integers only (int32 values, int64 intermediates), state preallocated at
init, no containers created in the control step. See docs/fixed_point.md and docs/porting.md.
"""
