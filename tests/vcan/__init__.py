"""Run commands inside a real Linux kernel with vcan0/vcan1 under QEMU (see docs/vcan.md).

``guest`` is the harness (prepare a cached Debian kernel, boot it, run a command, collect its
exit code and output files); ``traffic`` makes and moves SoftArm frames on a SocketCAN bus.
"""
