"""The plant on a long hanging arm (the long-arm issue): the default basis's static tip within
1 % of the arm's length of a finer basis's. Eight modules here (about 1 s); 16 and 32, which
take 10 s to minutes, are in bench/plant_long_arms.py and docs/plant.md."""

from __future__ import annotations

import numpy as np

from bench.plant_long_arms import BASES, static_tip
from firmware.params import MODULE_LENGTH_M


def test_eight_modules_static_tip_is_within_one_percent_of_a_finer_basis() -> None:
    n = 8
    (_, coarse_orders, coarse_gauss), (_, fine_orders, fine_gauss) = BASES[0], BASES[-1]
    coarse, coarse_n = static_tip(n, coarse_orders, coarse_gauss)
    fine, fine_n = static_tip(n, fine_orders, fine_gauss)
    assert fine_n > 3 * coarse_n
    assert np.linalg.norm(fine[:2]) > 0.5  # the arm is bent: a real test of its shape
    assert np.linalg.norm(coarse - fine) < 0.01 * n * MODULE_LENGTH_M
