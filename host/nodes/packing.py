"""Host-side helpers shared by the tracker, the commander and the plant I/O (floats allowed).

The host builds its frames with the firmware's own codecs (firmware/codec.py), so every frame
on the bus is packed by exactly one implementation of the protocol.
"""

from __future__ import annotations

import math

import numpy as np

from firmware import frames
from firmware.codec import TxFrame

Q24 = float(1 << 24)
Q30 = float(1 << 30)


def frame_by_name(bus: frames.Bus, name: str) -> TxFrame:
    """The TxFrame of the frame called ``name`` on ``bus``; ValueError if there is none."""
    for fr in bus.frames:
        if fr.name == name:
            return TxFrame(fr)
    raise ValueError(f"frame {name!r} is not on bus {bus.name!r}")


def to_q24(values: np.ndarray) -> list[int]:
    """Floats -> Q24 ints (rounded)."""
    return [int(round(float(v) * Q24)) for v in np.ravel(values)]


def quaternion_xyz(rot: np.ndarray) -> tuple[float, float, float]:
    """Unit quaternion (x, y, z) of a rotation matrix with w >= 0 (the wire convention).

    Scalar IEEE double arithmetic in a fixed order (the norm's squares summed w, x, y, z
    from the left, no fused multiply-add), so that the result does not depend on the BLAS
    kernel numpy picks on the machine; hil_sim/c/plant_io.c computes the same bits."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(rot, dtype=np.float64).tolist()
    w = 0.5 * math.sqrt(max(0.0, 1.0 + r00 + r11 + r22))
    if w > 1e-3:
        x = (r21 - r12) / (4.0 * w)
        y = (r02 - r20) / (4.0 * w)
        z = (r10 - r01) / (4.0 * w)
    else:  # rotation by ~pi: from the largest diagonal element (the first of equal ones)
        r = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
        k = 0
        if r11 > r[k][k]:
            k = 1
        if r22 > r[k][k]:
            k = 2
        i, j = (k + 1) % 3, (k + 2) % 3
        v = [0.0, 0.0, 0.0]
        v[k] = 0.5 * math.sqrt(max(0.0, 1.0 + r[k][k] - r[i][i] - r[j][j]))
        v[i] = (r[i][k] + r[k][i]) / (4.0 * v[k])
        v[j] = (r[j][k] + r[k][j]) / (4.0 * v[k])
        w = (r[j][i] - r[i][j]) / (4.0 * v[k])
        x, y, z = v
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if w / norm < 0.0:
        return -(x / norm), -(y / norm), -(z / norm)
    return x / norm, y / norm, z / norm


def to_q30(values: np.ndarray) -> list[int]:
    """Floats -> Q30 ints (rounded)."""
    return [int(round(float(v) * Q30)) for v in np.ravel(values)]
