"""firmware/gravity_load.py: the kinematic-period feed-forward of the gravity-compensated law
in fixed point, against its float64 reference (host/reference/dynamics.py via
hil_sim.reference_loop._planned_gravity, the same inputs: every module's broadcast tip, the
own plan, the base gravity).

* The arc functions a, b, c and their slopes a'/t, b'/t, c'/t for theta in [0, 2.5] rad, the
  series threshold's both sides included: within ARC_TOL (measured 1.8e-6).
* Random arms of N = 1, 3, 8 and 16 modules (|k s| <= 1.2 rad, any plane, s in 0.8..1.2 L),
  every module: the planned gravity within GRAVITY_TOL (measured 1.8e-5 m/s^2) and G_i within
  G_TOL (measured 1.7e-5 kg m, 1.1 Q16 LSB; |G| up to 9.7 kg m at N = 16).
* The feed-forward allocates nothing (100 and 2000 calls at N = 8 leave
  sys.getallocatedblocks() unchanged, fresh interpreter, collector off).
* A bad module count or index is refused naming the field.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware.gravity_load import (
    GravityLoadConfig,
    GravityLoadState,
    arc_functions_q30,
    gravity_feedforward,
)
from hil_sim.reference_loop import _planned_gravity
from host.reference import dynamics
from host.reference.kinematics import position

Q24 = 1 << 24
ARC_TOL = 1e-5
GRAVITY_TOL = 1e-4  # m/s^2
G_TOL = 1e-4  # kg m


def test_arc_functions_match_the_float_ones() -> None:
    st = GravityLoadState()
    worst = 0.0
    for t in np.concatenate([np.linspace(0.0, 2.5, 400), [0.2499, 0.25, 0.2501]]):
        arc_functions_q30(round(t * Q24), st)
        ref = np.concatenate([dynamics._arc_functions(np.array(t)),
                              dynamics._arc_slopes(np.array(t))])
        worst = max(worst, float(np.abs(np.array(st.arc_q30) / 2**30 - ref).max()))
    assert worst < ARC_TOL


@pytest.mark.parametrize("n", [1, 3, 8, 16])
def test_feedforward_matches_the_float_reference(n: int) -> None:
    rng = np.random.default_rng(n)
    s = rng.uniform(0.8, 1.2, n) * 0.205
    q = np.stack([rng.uniform(-1.2, 1.2, n) / s, rng.uniform(-np.pi, np.pi, n), s], -1)
    tips = position(q)
    u_own = dynamics.strain_from_q(q)
    g0 = np.array([0.3, -0.2, 9.8])
    g_b, gmat = _planned_gravity(u_own, dynamics.strain_from_tip(tips), g0)
    tips_q = [round(x * Q24) for x in tips.ravel()]
    st = GravityLoadState()
    for i in range(n):
        gravity_feedforward(GravityLoadConfig(modules=n, index=i + 1), st, tips_q,
                            [round(x * Q24) for x in u_own[i]], [round(x * Q24) for x in g0])
        assert np.abs(np.array(st.g_plan_q24) / Q24 - g_b[i]).max() < GRAVITY_TOL
        assert np.abs(np.array(st.gmat_q16).reshape(3, 3) / 65536 - gmat[i]).max() < G_TOL


ALLOC_PROBE = """
import gc, sys
from firmware.gravity_load import GravityLoadConfig, GravityLoadState, gravity_feedforward
cfg, st = GravityLoadConfig(modules=8, index=3), GravityLoadState()
tips = [300000, -700000, 3400000] * 8
u = [8000000, 3000000, 100000]
g0 = [0, 0, 164000000]
def run(k):
    for n in range(k):
        tips[0] = 300000 + (n % 40) * 1000
        gravity_feedforward(cfg, st, tips, u, g0)
run(200)
gc.collect()
gc.disable()
deltas = []
for k in (100, 100, 2000):  # the first measurement warms the measuring up
    before = sys.getallocatedblocks()
    run(k)
    deltas.append(sys.getallocatedblocks() - before)
print(deltas[1], deltas[2])
"""


def test_feedforward_allocates_nothing() -> None:
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", ALLOC_PROBE], capture_output=True, text=True,
                         cwd=root, timeout=120, check=True)
    short, long = map(int, out.stdout.strip().splitlines()[-1].split())
    assert short == long == 0


@pytest.mark.parametrize("modules, index, field", [(0, 1, "modules"), (3, 4, "index"),
                                                   (3, True, "index")])
def test_bad_configuration_is_refused(modules: object, index: object, field: str) -> None:
    with pytest.raises(ValueError, match=f"gravity_load.{field}"):
        GravityLoadConfig(modules=modules, index=index)  # type: ignore[arg-type]
