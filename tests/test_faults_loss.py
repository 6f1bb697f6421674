"""Frame loss faults on the simulated bus: i.i.d. and Gilbert-Elliott rates match the
configuration within statistical tolerance, whole-bus vs per-receiver scope, time windows,
ID scope and per-frame scheduling."""

from __future__ import annotations

import math

import can
import pytest

from hil_sim.faults import FaultPlan, GilbertElliottLoss, IidLoss
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus

N_FRAMES = 4000
PERIOD = 200_000  # 200 us between frames


def _run(plan: FaultPlan, n_rx: int = 3, ids: tuple[int, ...] = (0x100,),
         n_frames: int = N_FRAMES) -> tuple[list[list[int]], SimBus]:
    """Frames numbered k (in byte 0..1) sent by TX; returns per receiver the numbers received."""
    sched = Scheduler()
    bus = SimBus(sched, "arm", faults=plan)
    tx = bus.attach("TX")
    rxs = [bus.attach(f"R{i}") for i in range(n_rx)]
    for k in range(n_frames):
        m = can.Message(arbitration_id=ids[k % len(ids)], is_extended_id=False,
                        data=k.to_bytes(2, "little") + bytes(6))
        sched.at(k * PERIOD, tx.send, m)
    sched.run_until(n_frames * PERIOD + 10**6)
    out = [[int.from_bytes(m.data[:2], "little") for m in r] for r in rxs]
    for p in (tx, *rxs):
        p.shutdown()
    return out, bus


def _within(measured: float, p: float, n: int, sigmas: float = 4.0) -> bool:
    return abs(measured - p) <= sigmas * math.sqrt(p * (1 - p) / n) + 1e-12


@pytest.mark.parametrize("p", [0.05, 0.3])
def test_iid_loss_per_receiver_rate_and_independence(p: float) -> None:
    got, bus = _run(FaultPlan([IidLoss(p=p, per_receiver=True)], seed=1))
    for r in got:
        assert _within(1 - len(r) / N_FRAMES, p, N_FRAMES)
    # independent receivers: frames lost at both R0 and R1 ~ p^2
    s0, s1 = set(got[0]), set(got[1])
    both = sum(1 for k in range(N_FRAMES) if k not in s0 and k not in s1) / N_FRAMES
    assert _within(both, p * p, N_FRAMES)
    assert bus.stats().nodes["R0"]["rx_lost"] == N_FRAMES - len(got[0])


def test_iid_whole_bus_loss_hits_every_receiver_together() -> None:
    got, _ = _run(FaultPlan([IidLoss(p=0.2)], seed=2))
    assert got[0] == got[1] == got[2]
    assert _within(1 - len(got[0]) / N_FRAMES, 0.2, N_FRAMES)


def _bursts(received: list[int], n: int) -> list[int]:
    have = set(received)
    runs, run = [], 0
    for k in range(n):
        if k in have:
            if run:
                runs.append(run)
            run = 0
        else:
            run += 1
    if run:
        runs.append(run)
    return runs


def test_gilbert_elliott_rate_and_burst_length_match() -> None:
    fault = GilbertElliottLoss.from_rate(0.2, 5.0, per_receiver=True)
    assert fault.mean_loss == pytest.approx(0.2)
    n = 20000
    got, _ = _run(FaultPlan([fault], seed=3), n_rx=2, n_frames=n)
    for r in got:
        loss = 1 - len(r) / n
        # bursty: the variance of the rate is larger than binomial; 10 % relative tolerance
        assert loss == pytest.approx(0.2, rel=0.1)
        bursts = _bursts(r, n)
        assert sum(bursts) / len(bursts) == pytest.approx(5.0, rel=0.12)
    # an i.i.d. loss of the same rate has mean burst 1 / (1 - p) = 1.25
    iid, _ = _run(FaultPlan([IidLoss(p=0.2, per_receiver=True)], seed=3), n_rx=1, n_frames=n)
    b = _bursts(iid[0], n)
    assert sum(b) / len(b) == pytest.approx(1.25, rel=0.08)


def test_gilbert_elliott_with_loss_in_both_states() -> None:
    fault = GilbertElliottLoss(p_good_to_bad=0.02, p_bad_to_good=0.2, loss_good=0.01,
                               loss_bad=0.5)
    n = 20000
    got, _ = _run(FaultPlan([fault], seed=9), n_rx=1, n_frames=n)
    assert 1 - len(got[0]) / n == pytest.approx(fault.mean_loss, rel=0.15)


def test_loss_scoped_by_window_ids_receivers_and_frame_numbers() -> None:
    t_start, t_end = 0.2, 0.4  # frames 1000..1999
    plan = FaultPlan([IidLoss(p=1.0, start_s=t_start, end_s=t_end, ids=frozenset({0x100}),
                              receivers=frozenset({"R1"}))], seed=4)
    got, _ = _run(plan, ids=(0x100, 0x101))
    assert len(got[0]) == N_FRAMES
    lost = set(range(N_FRAMES)) - set(got[1])
    assert lost == {k for k in range(1000, 2000) if k % 2 == 0}
    # per frame: the 10th..19th frame of ID 0x101
    plan = FaultPlan([IidLoss(p=1.0, ids=frozenset({0x101}), frames=(10, 20))], seed=4)
    got, _ = _run(plan, ids=(0x100, 0x101))
    assert set(range(N_FRAMES)) - set(got[0]) == {2 * k + 1 for k in range(10, 20)}


def test_bad_fault_parameters_name_the_field() -> None:
    with pytest.raises(ValueError, match="^p:"):
        IidLoss(p=1.5)
    with pytest.raises(ValueError, match="end_s"):
        IidLoss(p=0.1, start_s=2.0, end_s=1.0)
    with pytest.raises(ValueError, match="mean_burst"):
        GilbertElliottLoss.from_rate(0.1, 0.5)
    with pytest.raises(ValueError, match="frames"):
        IidLoss(p=0.1, frames=(5, 5))
    with pytest.raises(ValueError, match="faults\\[0\\]"):
        FaultPlan(["loss"])  # type: ignore[list-item]
