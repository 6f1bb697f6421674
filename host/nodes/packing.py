"""Host-side helpers shared by the tracker, the commander and the plant I/O (floats allowed).

The host builds its frames with the firmware's own codecs (firmware/codec.py), so every frame
on the bus is packed by exactly one implementation of the protocol.
"""

from __future__ import annotations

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


def quaternion_xyz(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z) of a rotation matrix with w >= 0 (the wire convention)."""
    r = np.asarray(rot, dtype=np.float64)
    w = 0.5 * np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2]))
    if w > 1e-3:
        x = (r[2, 1] - r[1, 2]) / (4.0 * w)
        y = (r[0, 2] - r[2, 0]) / (4.0 * w)
        z = (r[1, 0] - r[0, 1]) / (4.0 * w)
        q = np.array([w, x, y, z])
    else:  # rotation by ~pi: take the largest diagonal element
        k = int(np.argmax(np.diag(r)))
        i, j = (k + 1) % 3, (k + 2) % 3
        v = np.zeros(3)
        v[k] = 0.5 * np.sqrt(max(0.0, 1.0 + r[k, k] - r[i, i] - r[j, j]))
        v[i] = (r[i, k] + r[k, i]) / (4.0 * v[k])
        v[j] = (r[j, k] + r[k, j]) / (4.0 * v[k])
        w = (r[j, i] - r[i, j]) / (4.0 * v[k])
        q = np.array([w, *v])
    q = q / np.linalg.norm(q)
    if q[0] < 0.0:
        q = -q
    return q[1:]


def to_q30(values: np.ndarray) -> list[int]:
    """Floats -> Q30 ints (rounded)."""
    return [int(round(float(v) * Q30)) for v in np.ravel(values)]
