"""Which shapes the arm can hold: the chamber pressures of a static shape, and a seeded
generator of shape targets that the plant holds within the pressure limits (the long-arm issue).

A shape is N constant-curvature configurations cc_i = [k, phi, s] (DESIGN.md's convention
frames). The chambers act on each module's mean bending and stretch (the degree-0 coordinates
of the strain basis); the plant's other coordinates (e.g. the linear part of the curvature)
follow the loads. :func:`holding_pressures` fixes the actuated coordinates at the shape's and
solves the rest of the static equilibrium K q = F(q) + B u (Newton on the unactuated rows),
then the pressures u from the actuated rows. :func:`feasible_targets` draws shapes of a
strategy's family from a stated distribution and keeps those whose pressures lie within the
limits, with a margin left for the controller. :func:`feasible_formations` does the same for
Formation references through a GIVEN target (the hot-plug scenarios, issue 19): shapes drawn
around the planar arc through the target, in the physical arm's flange frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from firmware.params import MODULE_LENGTH_M, P_MAX_PA, P_MIN_PA
from host.plant.integrator import DivergenceError
from host.plant.plant import Plant, PlantConfig
from host.reference.kinematics import position, tip_position
from host.reference.laws import branch_hints
from host.reference.shapes import (
    convention_from_flange,
    family_shape,
    flange_arc_through_target,
    flange_tip_position,
    offset_to_target,
)

F64 = NDArray[np.float64]

#: the generator's distribution (documented in docs/plant.md): total bend of the arm [rad],
#: arc length per module as a fraction of the rest length
TOTAL_BEND_RAD: tuple[float, float] = (0.3, 1.2)
ARC_FRACTION: tuple[float, float] = (0.9, 1.1)
#: pressure margin [Pa] kept inside [P_MIN, P_MAX] for the controller's authority
MARGIN_PA: float = 0.5e6
#: the formation references' distribution around the flange arc through the target
#: [k, phi, s]: each module's k times 1 + u, phi plus u [rad], s times 1 + u/10, with
#: u uniform in [-FORMATION_SPREAD, FORMATION_SPREAD], before the common offset is solved
FORMATION_SPREAD: float = 0.5


def holding_pressures(plant: Plant, cc: ArrayLike, tol: float = 1e-10) -> tuple[F64, F64]:
    """(chamber pressures (N, 3) [Pa], strain coordinates q (n,)) of the static equilibrium
    of ``plant`` (its gravity, at rest) whose modules' mean strains are those of ``cc``
    (N, 3) = [k 1/m, phi rad, s m]. Unclamped: pressures outside [P_MIN, P_MAX] mean the
    chambers cannot hold the shape. DivergenceError if Newton does not converge."""
    m = plant.model
    q = plant.q_from_cc(cc)
    force_map = plant.actuation_map
    actuated = np.flatnonzero(np.any(force_map != 0.0, axis=1))
    free = np.setdiff1d(np.arange(m.n), actuated)
    k = m.stiffness

    def residual(x: F64) -> F64:
        ev = m.evaluate(x, dynamics=True)
        assert ev.force is not None
        return k * x - ev.force

    r = residual(q)
    scale = np.max(np.abs(k * q)) + m.total_mass() * 10.0 + 1.0
    for _ in range(50):
        if free.size == 0 or np.max(np.abs(r[free])) < tol * scale:
            break
        jac = np.empty((free.size, free.size))
        for col, j in enumerate(free):
            eps = 1e-7 * max(1.0, abs(q[j]))
            dq = q.copy()
            dq[j] += eps
            jac[:, col] = (residual(dq)[free] - r[free]) / eps
        q[free] -= np.linalg.solve(jac, r[free])
        if not np.all(np.isfinite(q)):
            break
        r = residual(q)
    else:
        raise DivergenceError("holding_pressures: Newton did not converge on the free strains")
    if not np.all(np.isfinite(q)):
        raise DivergenceError("holding_pressures: Newton diverged on the free strains")
    dp = np.linalg.solve(force_map[actuated], r[actuated])
    return dp.reshape(-1, 3) + plant.config.chambers.p_bias_pa, q


@dataclass(frozen=True)
class FeasibleTarget:
    """A shape that the plant holds: its configurations cc (N, 3), tip target [m] in {S_0},
    local tip positions p_ref (N, 3) [m] (Formation's references) and holding pressures
    (N, 3) [Pa]."""

    strategy: str
    cc: F64
    target: F64
    p_ref: F64
    pressures_pa: F64


#: the frames a drawn family shape is the strategy's in: DESIGN.md's convention chain, or the
#: physical arm's flange frames (what its pose sensors, the gravity law's family model and
#: the sweeps' shape residual use)
SHAPE_FRAMES: tuple[str, ...] = ("convention", "flange")


def draw_shape(n: int, strategy: str, rng: np.random.Generator,
               frames: str = "convention") -> F64:
    """A shape (N, 3) in the convention frames of the strategy's family: the arm's total bend
    uniform in TOTAL_BEND_RAD; the bending plane phi uniform in [-pi, pi); each s uniform in
    ARC_FRACTION of the rest length. Consensus: every module the same [k, phi, s].
    Bipartite: the alternating family of such a module. Formation: each module its own
    phi and s, the total bend split by uniform random weights (Dirichlet(1)).
    ``frames="flange"`` (Consensus, Bipartite): the family in the modules' flange frames
    (the same draws), returned in the convention frames (``convention_from_flange``)."""
    bend = rng.uniform(*TOTAL_BEND_RAD)
    if strategy == "formation":
        weights = rng.dirichlet(np.ones(n))
        s = rng.uniform(*ARC_FRACTION, n) * MODULE_LENGTH_M
        phi = rng.uniform(-np.pi, np.pi, n)
        return np.stack([bend * weights / s, phi, s], axis=-1)
    s = rng.uniform(*ARC_FRACTION) * MODULE_LENGTH_M
    phi = rng.uniform(-np.pi, np.pi)
    shape = family_shape(np.array([bend / (n * s), phi, s]), n, strategy)
    return convention_from_flange(shape) if frames == "flange" else shape


def held_within(plant: Plant, cc: F64, margin_pa: float) -> F64 | None:
    """The pressures (N, 3) [Pa] with which ``plant`` holds the shape ``cc`` (N, 3), if it
    has that static equilibrium with every pressure within [P_MIN + margin_pa,
    P_MAX - margin_pa]; else None."""
    try:
        pressures, _ = holding_pressures(plant, cc)
    except DivergenceError:
        return None
    if pressures.min() < P_MIN_PA + margin_pa or pressures.max() > P_MAX_PA - margin_pa:
        return None
    return pressures


def feasible_targets(n: int, strategy: str, count: int, seed: int,
                     config: PlantConfig | None = None, margin_pa: float = MARGIN_PA,
                     max_draws: int = 1000, frames: str = "convention"
                     ) -> tuple[list[FeasibleTarget], int]:
    """(``count`` shapes of the family that ``config``'s plant (default: hanging, N
    modules) holds with every pressure within [P_MIN + margin, P_MAX - margin], the number
    of drawn shapes dropped). Seeded: the same arguments give the same targets. ValueError
    if ``max_draws`` draws do not give ``count``. ``frames``: the frames the shapes are of
    the family in (``draw_shape``; "flange" for Consensus and Bipartite only); cc is in
    the convention frames either way."""
    if strategy not in ("consensus", "bipartite", "formation"):
        raise ValueError(f"strategy: must be consensus, bipartite or formation, got {strategy!r}")
    if frames not in SHAPE_FRAMES:
        raise ValueError(f"frames: must be one of {SHAPE_FRAMES}, got {frames!r}")
    if frames == "flange" and strategy == "formation":
        raise ValueError("frames: 'flange' draws Consensus and Bipartite shapes, not formation "
                         "(feasible_formations draws flange-frame references)")
    plant = Plant(config if config is not None else PlantConfig(n_modules=n))
    if plant.n_modules != n:
        raise ValueError(f"config: has {plant.n_modules} modules, the targets {n}")
    rng = np.random.default_rng(seed)
    kept: list[FeasibleTarget] = []
    dropped = 0
    for _ in range(max_draws):
        if len(kept) == count:
            return kept, dropped
        cc = draw_shape(n, strategy, rng, frames)
        pressures = held_within(plant, cc, margin_pa)
        if pressures is None:
            dropped += 1
            continue
        kept.append(FeasibleTarget(strategy, cc, tip_position(cc), position(cc), pressures))
    if len(kept) == count:
        return kept, dropped
    raise ValueError(f"feasible_targets: {len(kept)} of {count} feasible {strategy} shapes of "
                     f"{n} modules in {max_draws} draws ({dropped} dropped)")


@dataclass(frozen=True)
class FeasibleFormation:
    """Formation references through ``target`` [m] that the physical arm holds: the shape
    q (N, 3) [1/m, rad, m] in the modules' flange frames (what their pose sensors measure),
    the same shape cc (N, 3) in DESIGN.md's convention frames (Plant.q_from_cc's), the
    references p_ref (N, 3) [m] = p(q_i) (the modules' local tips there) and the holding
    pressures (N, 3) [Pa]."""

    target: F64
    q: F64
    cc: F64
    p_ref: F64
    pressures_pa: F64

    @property
    def margin_pa(self) -> float:
        """The smallest distance [Pa] of any holding pressure to [P_MIN, P_MAX]."""
        return float(min(self.pressures_pa.min() - P_MIN_PA, P_MAX_PA - self.pressures_pa.max()))


def feasible_formations(target: ArrayLike, n: int, count: int, seed: int,
                        config: PlantConfig | None = None, margin_pa: float = MARGIN_PA,
                        max_draws: int = 200) -> tuple[list[FeasibleFormation], int]:
    """(``count`` formation references for ``target`` [m] whose shape ``config``'s plant
    (default: hanging, N modules) holds with every pressure within [P_MIN + margin,
    P_MAX - margin], the number of drawn references dropped).

    Each draw perturbs the planar arc of N equal modules through the target
    (``flange_arc_through_target``) module by module (FORMATION_SPREAD), takes the
    perturbed local tips as references and solves their common offset c so that the arm
    chained at its flanges reaches the target (``offset_to_target``), which is the shape
    the Formation law converges to on the plant: p_i = p_ref,i + c. Dropped: draws with no
    such offset (tip error above 1e-9 m), a module outside s in [0.8, 1.25] L or
    |k s| >= 1.5 (formation_for_target's limits), no static equilibrium, or a pressure
    inside the margin. Seeded: the same arguments give the same references. ValueError if
    the target is on no arc of N modules or ``max_draws`` draws do not give ``count``."""
    tgt = np.asarray(target, dtype=np.float64)
    plant = Plant(config if config is not None else PlantConfig(n_modules=n))
    if plant.n_modules != n:
        raise ValueError(f"config: has {plant.n_modules} modules, the references {n}")
    arc = flange_arc_through_target(tgt, n)
    rng = np.random.default_rng(seed)
    kept: list[FeasibleFormation] = []
    dropped = 0
    for _ in range(max_draws):
        if len(kept) == count:
            return kept, dropped
        u = rng.uniform(-FORMATION_SPREAD, FORMATION_SPREAD, (3, n))
        drawn = np.stack([arc[0] * (1.0 + u[0]), arc[1] + u[1], arc[2] * (1.0 + u[2] / 10.0)],
                         axis=-1)
        p_drawn = position(drawn)
        q = offset_to_target(p_drawn, branch_hints(p_drawn), tgt, flange_tip_position)
        in_limits = (np.all((q[:, 2] > 0.8 * MODULE_LENGTH_M) & (q[:, 2] < 1.25 * MODULE_LENGTH_M))
                     and np.all(np.abs(q[:, 0] * q[:, 2]) < 1.5))
        if not in_limits or np.linalg.norm(flange_tip_position(q) - tgt) >= 1e-9:
            dropped += 1
            continue
        cc = convention_from_flange(q)
        pressures = held_within(plant, cc, margin_pa)
        if pressures is None:
            dropped += 1
            continue
        kept.append(FeasibleFormation(tgt.copy(), q, cc, position(q), pressures))
    if len(kept) == count:
        return kept, dropped
    raise ValueError(f"feasible_formations: {len(kept)} of {count} formation references of "
                     f"{n} modules for target {tgt.tolist()} in {max_draws} draws "
                     f"({dropped} dropped)")
