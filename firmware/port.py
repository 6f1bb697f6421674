"""The firmware's only view of a CAN controller: a transmit port (the narrow waist).

On a microcontroller this is the CAN peripheral's mailbox write; in the simulator and on a
python-can bus it is an adapter outside the firmware (``BusTxPort`` in host/nodes/canport.py,
``SafeTxPort`` in hil_sim/runtime/pump.py). Receiving is the other way
round: whoever owns the controller calls ``ModuleNode.on_arm_frame`` / ``on_hil_frame`` from
its receive interrupt (or poll loop). The firmware never imports python-can.
"""

from __future__ import annotations

from typing import Protocol


class TxPort(Protocol):
    """Queue one classic or FD data frame with an 11-bit ID for transmission."""

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        """Queue data[:length] under can_id; False if the transmit queue is full."""
        ...


class NullPort:
    """A port that drops every frame (a node whose channel is not connected)."""

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        """Drop the frame; always False."""
        return False
