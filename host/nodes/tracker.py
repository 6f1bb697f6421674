"""The tip tracker (an external sensor, e.g. an EM tracker) as a node on the arm bus.

It measures the world pose of the arm's tip frame {S_N} in {S_0} and sends it as the
TrackerPosition and TrackerOrientation frames with the same alive counter, so the leader only
combines halves of one sample (docs/protocol.md).
"""

from __future__ import annotations

import numpy as np

from firmware import frames
from firmware.codec import TxFrame
from host.nodes.packing import frame_by_name, quaternion_xyz, to_q24, to_q30


class TipTracker:
    """Encodes tracker samples into the two tracker frames (classic or FD arm bus)."""

    def __init__(self, modules: int, fd: bool = False) -> None:
        bus = frames.arm_bus(modules, fd=fd)
        self.position: TxFrame = frame_by_name(bus, "TrackerPosition")
        self.orientation: TxFrame = frame_by_name(bus, "TrackerOrientation")
        self._fx = [0] * 5

    def encode(self, tip_m: np.ndarray, rot: np.ndarray) -> tuple[TxFrame, TxFrame]:
        """Pack one sample (tip [m] in {S_0}, orientation matrix); returns both frames."""
        tip = np.asarray(tip_m, dtype=np.float64)
        if tip.shape != (3,) or not np.all(np.isfinite(tip)):
            raise ValueError(f"tracker tip: expected 3 finite values, got {tip_m!r}")
        self._fx[2:5] = to_q24(tip)
        self.position.encode(self._fx)
        self._fx[2:5] = to_q30(quaternion_xyz(rot))
        self.orientation.encode(self._fx)
        return self.position, self.orientation
