"""Legendre strain basis of one module (the GVS "Phi(X)" matrix).

Strain xi(X) = xi_ref + Phi(X) q_module with X in [0, L] the reference arc length [m] and
xi = [w_x, w_y, w_z, v_x, v_y, v_z] (see lie.py): w_x, w_y bending curvature [1/m], w_z torsion
[1/m], v_x, v_y shear [1], v_z stretch [1] (v_z = 1 is the rest length). Each active strain
component c has order p_c >= 0 and uses Legendre polynomials P_0..P_p_c of x = 2 X / L - 1,
so the coordinate of P_0 is the mean strain over the module (order 0 = piecewise constant).

Strain groups and their components: "bend" -> (w_x, w_y), "torsion" -> (w_z,),
"shear" -> (v_x, v_y), "stretch" -> (v_z,). A group with order < 0 (or absent) is off.
Coordinate order within a module: components 0..5, then polynomial degree.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

GROUPS: dict[str, tuple[int, ...]] = {
    "bend": (0, 1),
    "torsion": (2,),
    "shear": (3, 4),
    "stretch": (5,),
}

#: default: linear bending in both planes, constant stretch (5 coordinates per module)
DEFAULT_ORDERS: dict[str, int] = {"bend": 1, "stretch": 0}


def legendre(x: F64, order: int) -> F64:
    """P_0..P_order at x (..., ) -> (..., order + 1), three-term recurrence."""
    out = np.empty(np.shape(x) + (order + 1,))
    out[..., 0] = 1.0
    if order >= 1:
        out[..., 1] = x
    for n in range(1, order):
        out[..., n + 1] = ((2 * n + 1) * x * out[..., n] - n * out[..., n - 1]) / (n + 1)
    return out


def legendre_integral(x: F64, order: int) -> F64:
    """Antiderivatives int_{-1}^{x} P_n (..., order + 1): (P_{n+1} - P_{n-1}) / (2n + 1), n >= 1."""
    p = legendre(x, order + 1)
    out = np.empty(np.shape(x) + (order + 1,))
    out[..., 0] = x + 1.0
    for n in range(1, order + 1):
        out[..., n] = (p[..., n + 1] - p[..., n - 1]) / (2 * n + 1)
    return out


@dataclass(frozen=True)
class StrainBasis:
    """Which strain components a module has and at which Legendre order.

    orders: group name ("bend", "torsion", "shear", "stretch") -> order (>= 0 on, < 0 off).
    """

    orders: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_ORDERS))

    def __post_init__(self) -> None:
        for name, order in self.orders.items():
            if name not in GROUPS:
                raise ValueError(f"orders: unknown strain group {name!r} (use {list(GROUPS)})")
            if int(order) != order:
                raise ValueError(f"orders[{name!r}] must be an integer, got {order!r}")
            if order > 8:
                raise ValueError(f"orders[{name!r}] = {order} is above the supported 8")
        if not any(o >= 0 for o in self.orders.values()):
            raise ValueError("orders: at least one strain group must be on")

    def component_orders(self) -> tuple[int, ...]:
        """Order of each of the 6 strain components (-1 = off)."""
        out = [-1] * 6
        for name, order in self.orders.items():
            for comp in GROUPS[name]:
                out[comp] = int(order)
        return tuple(out)

    @property
    def size(self) -> int:
        """Number of coordinates of one module."""
        return sum(o + 1 for o in self.component_orders() if o >= 0)

    def index(self, component: int, degree: int) -> int:
        """Coordinate index of (strain component 0..5, Legendre degree) within the module."""
        k = 0
        for comp, order in enumerate(self.component_orders()):
            if comp == component:
                if not 0 <= degree <= order:
                    raise ValueError(f"component {component} has no degree {degree}")
                return k + degree
            k += order + 1 if order >= 0 else 0
        raise ValueError(f"component {component} is not a strain component (0..5)")

    def has(self, component: int) -> bool:
        """Whether strain component 0..5 is active."""
        return self.component_orders()[component] >= 0

    def _assemble(self, values: F64) -> F64:
        """(..., 6, size) matrix from per-degree values (..., maxorder + 1)."""
        out = np.zeros(values.shape[:-1] + (6, self.size))
        k = 0
        for comp, order in enumerate(self.component_orders()):
            if order < 0:
                continue
            out[..., comp, k : k + order + 1] = values[..., : order + 1]
            k += order + 1
        return out

    def matrix(self, x_ref: F64, length: float) -> F64:
        """Phi at reference arc lengths x_ref [m] (...,) -> (..., 6, size)."""
        top = max(self.component_orders())
        return self._assemble(legendre(2.0 * np.asarray(x_ref) / length - 1.0, top))

    def integral(self, a: F64, b: F64, length: float) -> F64:
        """int_a^b Phi(X) dX [m] over reference intervals (...,) -> (..., 6, size)."""
        top = max(self.component_orders())
        ia = legendre_integral(2.0 * np.asarray(a) / length - 1.0, top)
        ib = legendre_integral(2.0 * np.asarray(b) / length - 1.0, top)
        return self._assemble((ib - ia) * (length / 2.0))

    def gram_diagonal(self, length: float) -> F64:
        """int_0^L P_n(x)^2 dX = L / (2n + 1) for each coordinate (size,)."""
        out = np.empty(self.size)
        k = 0
        for order in self.component_orders():
            if order < 0:
                continue
            out[k : k + order + 1] = length / (2.0 * np.arange(order + 1) + 1.0)
            k += order + 1
        return out

    def components(self) -> F64:
        """Strain component 0..5 of each coordinate (size,) as int."""
        out = []
        for comp, order in enumerate(self.component_orders()):
            if order >= 0:
                out.extend([comp] * (order + 1))
        return np.array(out, dtype=np.int64)

    def degrees(self) -> F64:
        """Legendre degree of each coordinate (size,) as int."""
        out: list[int] = []
        for order in self.component_orders():
            if order >= 0:
                out.extend(range(order + 1))
        return np.array(out, dtype=np.int64)
