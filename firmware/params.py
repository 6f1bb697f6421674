"""Physical parameters shared by the firmware and the plant (floats: used only at init).

The reference arm is the paper's (section V-B). The chamber geometry below is this project's
design; the firmware's actuation matrix A and the plant's actuation model both read it, so they
describe the same chambers.

Actuation design (DESIGN.md, "Actuation"): three pneumatic chambers per module, centroids at
radius CHAMBER_RADIUS_M and angles 0, 120, 240 degrees about the module's local z axis, measured
from local x. Each chamber runs the whole module length. A module is built pre-loaded so that at
the bias pressure P_BIAS_PA in all three chambers it has its rest length L (e.g. by a
pre-compressed helical reinforcement), so pressures above the bias extend it and pressures below
shorten it. With gauge pressures p_j limited to [P_MIN_PA, P_MAX_PA] and dp_j = p_j - P_BIAS_PA:

    axial force   F   = A_c * sum_j dp_j                                  [N]
    moment        M_x = A_c * r_c * sum_j dp_j * sin(theta_j)             [N m]
                  M_y = -A_c * r_c * sum_j dp_j * cos(theta_j)            [N m]

in the module's local cross-section frame (an extending chamber at +y bends the module with
phi = 0, k > 0, i.e. towards -y, as in DESIGN.md's convention R = Rz(phi) Rx(k s)). The bending
moment vector M = E I kappa with kappa = k (cos phi, sin phi, 0).

Sizing: E I = 6.36 N m^2 for the 60 mm module, so k = 3 1/m needs M = 19.1 N m. With the
pattern dp_j = dp cos(theta_j - psi), |M| = 1.5 A_c r_c dp, so the 4000 kPa of modulation around
the bias gives 45.9 N m (k up to 7.2 1/m at rest length without gravity) and +-5400 N axially
(+-19 % strain). The hardest paper case, 5-module Bipartite Consensus at the SoRoSim target,
needs k = 3.2 1/m at s = 1.07 L: 20.4 N m and 1980 N together, about 7.2 MPa in one chamber
before gravity, so the limits leave ~10 % margin. The chambers (12 mm bore at 17 mm) fit the
30 mm radius section with 5 mm walls. These pressures are hydraulic-level, far beyond a real
pneumatic soft arm, because the paper's module is stiff (E = 10 MPa); the design scales
linearly to softer materials (pressures scale with E).
"""

from __future__ import annotations

import math

# --- Reference module (paper, section V-B) -------------------------------------------------
MODULE_LENGTH_M: float = 0.205
#: the configuration box the laws clamp every command to: |k| <= K_MAX_PER_M [1/m],
#: S_MIN_FACTOR L <= s <= S_MAX_FACTOR L (the chambers' stroke around the rest length)
K_MAX_PER_M: float = 8.0
S_MIN_FACTOR: float = 0.7
S_MAX_FACTOR: float = 1.3
MODULE_DIAMETER_M: float = 0.06
YOUNG_MODULUS_PA: float = 10.0e6
POISSON_RATIO: float = 0.5
DENSITY_KG_M3: float = 1100.0
DAMPING_PA_S: float = 0.05e6
GRAVITY_M_S2: float = 9.81

# --- Chamber geometry (this project's design) ----------------------------------------------
CHAMBER_COUNT: int = 3
CHAMBER_ANGLES_RAD: tuple[float, float, float] = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)
CHAMBER_AREA_M2: float = 4.5e-4  # each chamber, circular bore of 12.0 mm radius
CHAMBER_RADIUS_M: float = 0.017  # centroid distance from the module axis
P_MIN_PA: float = 0.0  # absolute chamber pressure limits (gauge)
P_MAX_PA: float = 8.0e6
P_BIAS_PA: float = 4.0e6  # all chambers at this pressure: rest length L, straight
VALVE_TIME_CONSTANT_S: float = 0.02  # first-order pressure dynamics


def section_area_m2(diameter_m: float = MODULE_DIAMETER_M) -> float:
    """Cross-section area of a solid circular module [m^2]."""
    return math.pi * diameter_m * diameter_m / 4.0


def section_inertia_m4(diameter_m: float = MODULE_DIAMETER_M) -> float:
    """Second moment of area of a solid circular module about a diameter [m^4]."""
    return math.pi * diameter_m**4 / 64.0
