"""Which kernel steps the plant: the numpy reference (integrator.py) or the compiled C kernel
(kernel_c/), chosen by ``PlantConfig.kernel``.

"numpy" is the reference and the default. "c" is the same physics in one C call per step; where
it cannot be built (no compiler or no cffi) the plant runs the numpy kernel after a one-line
notice on stderr, except under ``CI=true``, where that raises ``KernelBuildError`` (a CI run
must test what it claims to test).
"""

from __future__ import annotations

import functools
import os
import sys

from host.plant.integrator import IntegratorParams, MidpointIntegrator
from host.plant.kernel_c.build import KernelBuildError
from host.plant.rod import ArmModel

KERNELS: tuple[str, ...] = ("numpy", "c")


def check_kernel(name: object) -> None:
    """ValueError naming the choices unless ``name`` is one of KERNELS."""
    if name not in KERNELS:
        raise ValueError(f"PlantConfig.kernel must be one of {KERNELS}, got {name!r}")


@functools.cache
def _notice(reason: str) -> None:
    """The fallback notice, once per process and reason."""
    print(f"plant: C kernel unavailable ({reason}); running the numpy kernel", file=sys.stderr)


def make_integrator(
    name: str, model: ArmModel, params: IntegratorParams
) -> tuple[MidpointIntegrator, str]:
    """(integrator, the kernel it runs) for kernel ``name`` (checked by check_kernel)."""
    check_kernel(name)
    if name == "c":
        from host.plant.kernel_c.binding import CMidpointIntegrator

        try:
            return CMidpointIntegrator(model, params), "c"  # type: ignore[return-value]
        except KernelBuildError as exc:
            if os.environ.get("CI") == "true":
                raise
            _notice(str(exc))
    return MidpointIntegrator(model, params), "numpy"
