"""A firmware node's transmit port (firmware.port.TxPort) on a python-can bus.

The firmware packs a frame into a byte buffer and hands it to its port; this adapter turns it
into one ``can.Message`` (11-bit ID; FD with bit rate switch for payloads over 8 bytes on an FD
bus) and sends it. The simulated loop, the wall-clock runtime and the HIL I/O all use it.
"""

from __future__ import annotations

import can


class BusTxPort:
    """firmware.port.TxPort on a python-can bus: one can.Message per frame."""

    def __init__(self, bus: can.BusABC, fd: bool) -> None:
        self.bus = bus
        self.fd = fd

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        msg = can.Message(arbitration_id=can_id, is_extended_id=False, data=bytes(data[:length]),
                          is_fd=self.fd and length > 8, bitrate_switch=self.fd and length > 8)
        self.bus.send(msg)
        return True
