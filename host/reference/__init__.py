"""The float64 reference the firmware is checked against (numpy; the algorithms are written
apart from firmware/, the reference arm's dimensions are firmware/params.py's).

Constant-curvature kinematics (:mod:`kinematics`), the distributed kinematic laws
(:mod:`laws`) and reachable targets of each strategy's shape family (:mod:`shapes`). The
closed loop of these laws is :mod:`hil_sim.reference_loop`.
"""
