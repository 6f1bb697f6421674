"""The largest commanded chamber pressure step from one plant period to the next
(hil_sim/pressure_steps.py), and the launch's per-event reduction of it over the plant's
records: the figure issue 19 bounds at each topology event (200 kPa)."""

from __future__ import annotations

import math

import numpy as np

from hil_sim.pressure_steps import CommandSteps, steps_after_events


def test_the_largest_step_between_consecutive_periods_is_kept_until_taken() -> None:
    steps = CommandSteps()
    cmd = np.full((3, 3), 4.0e5)
    steps.observe(cmd)
    assert steps.take() == 0.0  # one period: nothing to compare with
    cmd[1, 2] += 150e3
    steps.observe(cmd)  # +150 kPa on one chamber
    cmd[1, 2] -= 20e3
    steps.observe(cmd)  # -20 kPa
    cmd[0, 0] -= 30e3
    steps.observe(cmd)
    assert math.isclose(steps.take(), 150.0)
    assert steps.take() == 0.0  # taken: the next interval starts at 0
    cmd[2, 1] += 5e3
    steps.observe(cmd)
    assert math.isclose(steps.take(), 5.0)


def test_the_observed_command_is_copied_not_aliased() -> None:
    steps = CommandSteps()
    cmd = np.full((2, 3), 3.0e5)
    steps.observe(cmd)
    cmd += 250e3  # the caller's buffer changes in place (PlantIO's command array does)
    steps.observe(cmd)
    assert math.isclose(steps.take(), 250.0)


def test_an_arm_of_another_size_starts_a_new_comparison() -> None:
    steps = CommandSteps()
    steps.observe(np.full((5, 3), 4.0e5))
    steps.observe(np.full((6, 3), 9.0e5))  # a module added: not a step of 500 kPa
    assert steps.take() == 0.0
    grown = np.full((6, 3), 9.0e5)
    grown[5, 0] += 60e3
    steps.observe(grown)
    assert math.isclose(steps.take(), 60.0)


def test_each_event_takes_the_records_of_its_window() -> None:
    t = np.arange(0.02, 10.0, 0.02)  # records every 20 ms
    record_steps = np.zeros_like(t)
    record_steps[np.argmin(abs(t - 3.10))] = 80.0  # inside the first event's window
    record_steps[np.argmin(abs(t - 5.50))] = 500.0  # outside every window
    record_steps[np.argmin(abs(t - 7.02))] = 30.0  # the record that closes 7.0 + 0.02 s
    out = steps_after_events(t, record_steps, [3.0, 7.0, 9.99], window_s=2.0, record_s=0.02)
    assert out[0] == 80.0 and out[1] == 30.0
    assert math.isnan(out[2])  # no record after the last event
