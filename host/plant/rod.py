"""GVS (Geometric Variable Strain) kinematics and dynamics of an N-module Cosserat rod chain.

Each module i = 1..N is a Cosserat rod of reference length L with strain
xi(X) = xi_ref + Phi(X) q_i (basis.py; xi_ref = [0, 0, 0, 0, 0, 1], straight at rest length).
Module frames chain: the base of module i+1 is the tip of module i ({S_i}); {S_0} is the world.

Discretisation (SoRoSim style): n_gauss Gauss-Legendre points per module carry the inertia and
gravity integrals; the frames at those points and at the module tip follow from the base by
g_{j+1} = g_j exp(Omega_j) over the intervals between them, with the 4th-order (two-point
Gauss) Magnus expansion Omega_j = h/2 (xi_1 + xi_2) + sqrt(3)/12 h^2 [xi_1, xi_2] (exact for
constant strain, local error O(h^5) otherwise).
Body Jacobians J (6 x n) at the Gauss points come from the spatial sum
J_k = Ad_{g_k}^-1 sum_{j<k} Ad_{g_{j+1}} T(Omega_j) dOmega_j/dq, vectorised (prefix products and
cumulative sums, no Python loop over points).

Equations of motion (generalised coordinates q, all modules stacked):

    M(q) q'' = F(q, q') - K q - D q' + B u,
    M = sum_k w_k J_k^T Ms J_k,
    F = sum_k w_k J_k^T ( -Ms Jdot_k q' - [w x (I w); m w x v] + [0; m R_k^T g] )

with Ms = rho diag(I, I, 2I, A, A, A) per unit length, (w, v) = J_k q' the body twist, g the
gravity vector in {S_0}. F holds the Coriolis/centrifugal and gravity forces (C q' and -G).
K and D are constant and diagonal (Legendre orthogonality): K = int Phi^T diag(EI, EI, GJ,
k_s GA, k_s GA, EA) Phi dX, D = (eta / E) K (Kelvin-Voigt with the same ratio for shear).
B u: the chambers' internal stress resultant [M; F] (actuation.py) acts on the degree-0 bending
and stretch coordinates: int Phi^T [M; F] dX.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from firmware import params
from host.plant import lie
from host.plant.basis import StrainBasis

F64 = NDArray[np.float64]

_SQ3 = math.sqrt(3.0)

#: gravity along +z of {S_0}: the arm hangs from its base along +z (DESIGN.md)
HANGING: tuple[float, float, float] = (0.0, 0.0, params.GRAVITY_M_S2)
UPRIGHT: tuple[float, float, float] = (0.0, 0.0, -params.GRAVITY_M_S2)


@dataclass(frozen=True)
class RodParams:
    """Material and geometry of every module (SI units; defaults: the paper's module)."""

    length_m: float = params.MODULE_LENGTH_M
    diameter_m: float = params.MODULE_DIAMETER_M
    young_pa: float = params.YOUNG_MODULUS_PA
    poisson: float = params.POISSON_RATIO
    density_kg_m3: float = params.DENSITY_KG_M3
    damping_pa_s: float = params.DAMPING_PA_S
    #: gravity vector [m/s^2] in {S_0}; default hanging (+z)
    gravity_m_s2: tuple[float, float, float] = HANGING
    #: shear correction factor k_s in k_s G A (1.0: plain G A)
    shear_factor: float = 1.0

    def __post_init__(self) -> None:
        checks = {
            "length_m": self.length_m,
            "diameter_m": self.diameter_m,
            "young_pa": self.young_pa,
            "density_kg_m3": self.density_kg_m3,
            "shear_factor": self.shear_factor,
        }
        for name, value in checks.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"RodParams.{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.poisson) and -1.0 < self.poisson <= 0.5):
            raise ValueError(f"RodParams.poisson must be in (-1, 0.5], got {self.poisson!r}")
        if not (math.isfinite(self.damping_pa_s) and self.damping_pa_s >= 0.0):
            raise ValueError(
                f"RodParams.damping_pa_s must be finite and >= 0, got {self.damping_pa_s!r}"
            )
        g = np.asarray(self.gravity_m_s2, dtype=np.float64)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(
                f"RodParams.gravity_m_s2 must be 3 finite numbers, got {self.gravity_m_s2!r}"
            )

    @property
    def area_m2(self) -> float:
        """Cross-section area A [m^2]."""
        return params.section_area_m2(self.diameter_m)

    @property
    def inertia_m4(self) -> float:
        """Second moment of area I about a diameter [m^4]."""
        return params.section_inertia_m4(self.diameter_m)

    @property
    def shear_modulus_pa(self) -> float:
        """G = E / (2 (1 + nu)) [Pa]."""
        return self.young_pa / (2.0 * (1.0 + self.poisson))

    def section_stiffness(self) -> F64:
        """diag(EI, EI, GJ, k_s GA, k_s GA, EA) per strain component [N m^2 or N]."""
        e, g, a, i = self.young_pa, self.shear_modulus_pa, self.area_m2, self.inertia_m4
        ks = self.shear_factor
        return np.array([e * i, e * i, g * 2.0 * i, ks * g * a, ks * g * a, e * a])

    def section_inertia(self) -> F64:
        """Ms = rho diag(I, I, 2I, A, A, A) per unit reference length [kg m or kg/m]."""
        a, i = self.area_m2, self.inertia_m4
        return self.density_kg_m3 * np.array([i, i, 2.0 * i, a, a, a])


@dataclass
class Evaluation:
    """One evaluation of the model at (q, v): what the integrator and the sensors need."""

    rot: F64  #: node rotations (P, 3, 3) in {S_0}, nodes = Gauss points and module tips
    pos: F64  #: node positions (P, 3) [m] in {S_0}
    mass: F64 | None = None  #: M(q) (n, n)
    force: F64 | None = None  #: F(q, v) (n,): Coriolis/centrifugal + gravity, see module doc
    extras: dict[str, F64] = field(default_factory=dict)


class ArmModel:
    """The N-module GVS chain: constant matrices cached at construction, evaluate() per step."""

    def __init__(
        self,
        n_modules: int,
        rod: RodParams | None = None,
        basis: StrainBasis | None = None,
        n_gauss: int = 2,
    ) -> None:
        if int(n_modules) != n_modules or n_modules < 1:
            raise ValueError(f"n_modules must be an integer >= 1, got {n_modules!r}")
        if int(n_gauss) != n_gauss or not 1 <= n_gauss <= 12:
            raise ValueError(f"n_gauss must be an integer in [1, 12], got {n_gauss!r}")
        self.n_modules = int(n_modules)
        self.rod = rod if rod is not None else RodParams()
        self.basis = basis if basis is not None else StrainBasis()
        self.n_gauss = int(n_gauss)
        self.nm = self.basis.size
        self.n = self.nm * self.n_modules
        length = self.rod.length_m
        xg, wg = np.polynomial.legendre.leggauss(self.n_gauss)
        self.gauss_x = (xg + 1.0) * length / 2.0  # reference arc length in a module [m]
        self.gauss_w = wg * length / 2.0
        self.nn = self.n_gauss + 1  # nodes (= intervals) per module: Gauss points + tip
        self.n_nodes = self.nn * self.n_modules
        ends = np.concatenate([self.gauss_x, [length]])
        starts = np.concatenate([[0.0], self.gauss_x])
        h = ends - starts
        idx = np.arange(self.n_modules)
        # 4th-order Magnus: strain at the interval's two Gauss points
        self._phi1 = np.tile(
            self.basis.matrix(starts + h * (0.5 - _SQ3 / 6.0), length), (self.n_modules, 1, 1)
        )
        self._phi2 = np.tile(
            self.basis.matrix(starts + h * (0.5 + _SQ3 / 6.0), length), (self.n_modules, 1, 1)
        )
        self._phi1_g = self._block_diag(self._phi1)
        self._phi2_g = self._block_diag(self._phi2)
        self._half_h = np.tile(h / 2.0, self.n_modules)[:, None]  # (P, 1)
        self._c_h2 = np.tile(_SQ3 / 12.0 * h * h, self.n_modules)[:, None, None]  # (P, 1, 1)
        self._xi_ref = np.zeros(6)
        self._xi_ref[5] = 1.0
        node_module = np.repeat(idx, self.nn)
        self._quad_nodes = np.flatnonzero(
            np.tile(np.arange(self.nn) < self.n_gauss, self.n_modules)
        )
        self.tip_nodes = np.arange(self.n_modules) * self.nn + self.n_gauss
        self._quad_w = np.tile(self.gauss_w, self.n_modules)  # (Pq,)
        self._module_of_node = node_module
        self._phi_sum = self._half_h[:, :, None] * (self._phi1 + self._phi2)  # (P, 6, nm)
        ms = self.rod.section_inertia()
        self.section_mass = ms
        self._sqrt_wms = np.sqrt(self._quad_w[:, None] * ms[None, :])  # (Pq, 6)
        self._wms = self._quad_w[:, None] * ms[None, :]
        gram = self.basis.gram_diagonal(length)
        comps = self.basis.components()
        kdiag_mod = self.rod.section_stiffness()[comps] * gram
        self.stiffness = np.tile(kdiag_mod, self.n_modules)  # diagonal of K (n,)
        self.damping = self.stiffness * (self.rod.damping_pa_s / self.rod.young_pa)
        self.gravity = np.asarray(self.rod.gravity_m_s2, dtype=np.float64)
        self._scatter_idx = idx

    def _block_diag(self, local: F64) -> F64:
        """(P*6, n) global matrix from per-interval module-local blocks (P, 6, nm)."""
        big = np.zeros((self.n_modules, self.nn, 6, self.n_modules, self.nm))
        idx = np.arange(self.n_modules)
        big[idx, :, :, idx, :] = local.reshape(self.n_modules, self.nn, 6, self.nm)
        return big.reshape(self.n_nodes * 6, self.n)

    def module_tables(self) -> tuple[F64, F64, F64, F64, F64]:
        """The per-module constants (every module is the same) the C kernel takes:
        Phi at each interval's two Magnus points (n_gauss + 1, 6, nm) each, half interval
        lengths h / 2 (n_gauss + 1,) [m], Magnus commutator weights sqrt(3)/12 h^2
        (n_gauss + 1,) [m^2], Gauss weight x section inertia (n_gauss, 6) [kg m, kg/m]."""
        nn, ng = self.nn, self.n_gauss
        return (self._phi1[:nn], self._phi2[:nn], self._half_h[:nn, 0],
                self._c_h2[:nn, 0, 0], self._wms[:ng])

    # --- coordinates --------------------------------------------------------------------
    def module_slice(self, i: int) -> slice:
        """Slice of module i (0-based) in the stacked coordinates."""
        return slice(i * self.nm, (i + 1) * self.nm)

    def coordinate(self, module: int, component: int, degree: int = 0) -> int:
        """Index in q of (module 0-based, strain component 0..5, Legendre degree)."""
        return module * self.nm + self.basis.index(component, degree)

    # --- evaluation -----------------------------------------------------------------------
    def frames(self, q: F64) -> tuple[F64, F64, F64, tuple[F64, F64], F64, F64]:
        """(xi1, xi2 (P, 6) interval Gauss-point strains, Omega (P, 6), its lie.coefficients,
        node rotations (P, 3, 3), node positions (P, 3)).

        Omega = h/2 (xi1 + xi2) + sqrt(3)/12 h^2 [xi1, xi2] (4th-order Magnus for g' = g xi^).
        """
        xi1 = (self._phi1_g @ q).reshape(self.n_nodes, 6) + self._xi_ref
        xi2 = (self._phi2_g @ q).reshape(self.n_nodes, 6) + self._xi_ref
        omega = self._half_h * (xi1 + xi2) + self._c_h2[:, :, 0] * lie.ad_apply(xi1, xi2)
        coef = lie.coefficients(omega[:, :3])
        erot, epos = lie.exp_se3(omega, coef)
        g = lie.prefix_products(lie.homogeneous(erot, epos))
        return xi1, xi2, omega, coef, g[:, :3, :3], g[:, :3, 3]

    def evaluate(self, q: F64, v: F64 | None = None, dynamics: bool = True) -> Evaluation:
        """Frames, and with dynamics=True M(q) and F(q, v) (v None or zero: no velocity terms)."""
        xi1, xi2, omega, coef, rot, pos = self.frames(q)
        out = Evaluation(rot=rot, pos=pos)
        if not dynamics:
            return out
        moving = v is not None and bool(np.any(v))
        # dOmega/dq per interval (module-local columns)
        domega = self._phi_sum + self._c_h2 * (
            lie.ad_matrix(xi1) @ self._phi2 - lie.ad_matrix(xi2) @ self._phi1
        )
        omega_dot = omega_ddot = None
        if moving:
            assert v is not None
            vloc = v.reshape(self.n_modules, self.nm)[self._module_of_node]  # (P, nm)
            omega_dot = lie.matvec(domega, vloc)
            xi1_dot = lie.matvec(self._phi1, vloc)
            xi2_dot = lie.matvec(self._phi2, vloc)
            omega_ddot = 2.0 * self._c_h2[:, :, 0] * lie.ad_apply(xi1_dot, xi2_dot)  # at q'' = 0
        tmat, _, rate = lie.dexp_se3(omega, omega_dot, coef)  # (P, 6, 6)
        ad_nodes = lie.adjoint(rot, pos)  # Ad_{g_{j+1}}
        at = ad_nodes @ tmat
        wloc = at @ domega  # (P, 6, nm)
        wfull = np.zeros((self.n_modules, self.nn, 6, self.n_modules, self.nm))
        idx = self._scatter_idx
        wfull[idx, :, :, idx, :] = wloc.reshape(self.n_modules, self.nn, 6, self.nm)
        jspatial = np.cumsum(wfull.reshape(self.n_nodes, 6, self.n), axis=0)
        qn = self._quad_nodes
        rq = rot[qn]
        adinv = lie.adjoint_inv(rq, pos[qn])
        jbody = adinv @ jspatial[qn]  # (Pq, 6, n)
        jw = (jbody * self._sqrt_wms[:, :, None]).reshape(-1, self.n)
        out.mass = jw.T @ jw
        # gravity in the body frames, per unit length -> weighted node wrenches
        gbody = np.einsum("kji,j->ki", rq, self.gravity)
        wrench = np.zeros((qn.size, 6))
        wrench[:, 3:] = self._wms[:, 3:] * gbody
        if moving:
            assert omega_dot is not None and omega_ddot is not None and rate is not None
            sigma = lie.matvec(at, omega_dot)  # spatial twist increments
            vel = np.cumsum(sigma, axis=0)  # spatial velocity at nodes j+1
            acc_inc = lie.ad_apply(vel - sigma, sigma) + lie.matvec(
                ad_nodes, rate + lie.matvec(tmat, omega_ddot)
            )
            acc = np.cumsum(acc_inc, axis=0)
            eta = lie.matvec(adinv, vel[qn])
            zeta = lie.matvec(adinv, acc[qn])
            w_, v_ = eta[:, :3], eta[:, 3:]
            mom_w = self._wms[:, :3] * w_
            mom_v = self._wms[:, 3:] * v_
            wrench -= self._wms * zeta
            wrench[:, :3] -= lie.cross(w_, mom_w)
            wrench[:, 3:] -= lie.cross(w_, mom_v)
        out.force = jbody.reshape(-1, self.n).T @ wrench.reshape(-1)
        return out

    # --- energy ---------------------------------------------------------------------------
    def elastic_energy(self, q: F64) -> float:
        """0.5 q^T K q [J]."""
        return 0.5 * float(np.dot(self.stiffness * q, q))

    def gravity_energy(self, pos: F64) -> float:
        """-int rho A g . p dX [J] from node positions (quadrature at the Gauss points)."""
        m = self._wms[:, 3]
        return -float(np.dot(m, pos[self._quad_nodes] @ self.gravity))

    def total_mass(self) -> float:
        """Mass of the arm [kg]."""
        return float(np.sum(self._wms[:, 3]))
