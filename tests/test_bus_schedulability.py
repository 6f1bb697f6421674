"""Response-time analysis (Davis, Burns, Bril, Lukkien 2007) against hand-worked examples."""

from __future__ import annotations

from fractions import Fraction as F

import pytest

from host.bus import bitlen
from host.bus.schedulability import (
    Bus,
    Flow,
    analyse,
    expected_load,
    largest_ok,
    transmission_time,
    verdict,
    worst_case_load,
)

MS = F(1, 1000)
# 8-byte frames, 11-bit IDs: C = 135 bits; at 135 kbit/s that is exactly 1 ms, tau_bit = 1/135 ms
BUS_135K = Bus(135_000)


def _davis_example(deadline_c: F | None = None) -> list[Flow]:
    """Davis et al. 2007, section 3.1: A, B, C with C = 1 ms, T = 2.5, 3.5, 3.5 ms."""
    return [
        Flow("A", 1, 8, F(5, 2) * MS),
        Flow("B", 2, 8, F(7, 2) * MS),
        Flow("C", 3, 8, F(7, 2) * MS, deadline=deadline_c),
    ]


def test_transmission_time_is_davis_formula() -> None:
    for n in range(9):
        bits = 34 + 8 * n + 13 + (34 + 8 * n - 1) // 4
        assert transmission_time(Flow("x", 1, n, 0.01), Bus(1_000_000)) == F(bits, 1_000_000)
    assert transmission_time(Flow("x", 1, 8, 0.01), BUS_135K) == MS


def test_davis_example_by_hand() -> None:
    """Worked by hand (times in ms, C = 1, tau = 1/135):

    A: B = 1 (C of B or C). t = 1 + ceil(t/2.5): 1 -> 2 -> 2; Q = 1; w(0) = 1; R = 1 + 1 = 2.
    B: B = 1. t = 1 + ceil(t/2.5) + ceil(t/3.5): 1 -> 3 -> 4 -> 5 -> 5; Q = ceil(5/3.5) = 2.
       q=0: w = 1 + ceil((w+tau)/2.5): 1 -> 2 -> 2;               R(0) = 2 + 1 = 3
       q=1: w = 2 + ceil((w+tau)/2.5): 2 -> 3 -> 4 -> 4;           R(1) = 4 - 3.5 + 1 = 1.5
       R_B = 3.
    C: B = 0 (lowest). t = ceil(t/2.5) + 2 ceil(t/3.5): 1 -> 3 -> 4 -> 6 -> 7 -> 7 (> T = 3.5);
       Q = ceil(7/3.5) = 2.
       q=0: w = ceil((w+tau)/2.5) + ceil((w+tau)/3.5): 0 -> 2 -> 2;  R(0) = 2 + 1 = 3
       q=1: w = 1 + ceil((w+tau)/2.5) + ceil((w+tau)/3.5): 1 -> 3 -> 4 -> 5 -> 6 -> 6;
            R(1) = 6 - 3.5 + 1 = 3.5
       R_C = 3.5: the SECOND instance in the busy period is the worst; the original analysis
       (q = 0 only) gives the optimistic 3.
    """
    res = {r.flow.name: r for r in analyse(_davis_example(), BUS_135K)}
    got = {k: (r.blocking, r.busy_period, r.instances, r.response_time) for k, r in res.items()}
    assert got["A"] == pytest.approx((1e-3, 2e-3, 1, 2e-3), rel=1e-12)
    assert got["B"] == pytest.approx((1e-3, 5e-3, 2, 3e-3), rel=1e-12)
    assert got["C"] == pytest.approx((0.0, 7e-3, 2, 3.5e-3), rel=1e-12)
    assert res["C"].busy_period > float(F(7, 2) * MS)  # busy period exceeds the period
    assert all(r.schedulable for r in res.values())  # C meets D = 3.5 ms exactly


def test_davis_example_second_instance_misses_tighter_deadline() -> None:
    # D_C = 3.25 ms: the original analysis (R = 3) would accept it; the revised one does not.
    res = {r.flow.name: r for r in analyse(_davis_example(F(13, 4) * MS), BUS_135K)}
    assert res["C"].response_time == pytest.approx(3.5e-3, rel=1e-12)
    assert not res["C"].schedulable
    assert not verdict(_davis_example(F(13, 4) * MS), BUS_135K).ok


def test_queuing_jitter_by_hand() -> None:
    """H: T = 5, J = 4.5; L: T = 10, J = 0 (ms, C = 1).

    H: B = 1, t = 1 + ceil((t + 4.5)/5): 1 -> 3 -> 3 (ceil(7.5/5) = 2); Q = ceil(7.5/5) = 2.
       q=0: w = 1;  R(0) = 4.5 + 1 + 1 = 6.5 > 5 -> unschedulable.
       q=1: w = 2;  R(1) = 4.5 + 2 - 5 + 1 = 2.5.
    L: B = 0, w = ceil((w + 4.5 + tau)/5): 0 -> 1 -> 2 -> 2 (jitter lets two H frames in);
       t = ceil((t+4.5)/5) + ceil(t/10): 1 -> 3 -> 3; Q = 1; R = 2 + 1 = 3.
    """
    flows = [Flow("H", 0x10, 8, 5 * MS, jitter=F(9, 2) * MS), Flow("L", 0x20, 8, 10 * MS)]
    res = {r.flow.name: r for r in analyse(flows, BUS_135K)}
    assert (res["H"].instances, res["H"].busy_period) == (2, pytest.approx(3e-3, rel=1e-12))
    assert res["H"].response_time == pytest.approx(6.5e-3, rel=1e-12)
    assert not res["H"].schedulable
    assert res["L"].response_time == pytest.approx(3e-3, rel=1e-12) and res["L"].schedulable


def test_overload_is_unschedulable_not_a_hang() -> None:
    flows = [Flow(f"m{i}", i, 8, 2 * MS) for i in range(3)]  # U = 1.5
    res = analyse(flows, BUS_135K)
    assert res[0].schedulable and not res[2].schedulable
    assert res[2].response_time == float("inf")
    assert worst_case_load(flows, BUS_135K) == pytest.approx(1.5)


def test_priority_order_standard_before_extended_with_same_base_id() -> None:
    std = Flow("std", 0x100, 8, 0.01)
    ext = Flow("ext", 0x100 << 18, 8, 0.01, extended=True)
    assert [r.flow.name for r in analyse([ext, std], Bus(500_000))] == ["std", "ext"]
    with pytest.raises(ValueError, match="can_id"):
        analyse([std, Flow("dup", 0x100, 1, 0.01)], Bus(500_000))


def test_fd_flow_uses_two_bitrates() -> None:
    flow = Flow("fd", 0x10, 12, 0.001, fd=True, brs=True)
    worst = bitlen.worst_case_length(12, fd=True, brs=True)
    c = transmission_time(flow, Bus(500_000, 2_000_000))
    assert c == F(worst.nominal_bits, 500_000) + F(worst.data_bits, 2_000_000)
    with pytest.raises(ValueError, match="data_bitrate"):
        transmission_time(flow, Bus(500_000))


def test_expected_load_below_worst_case() -> None:
    flows = [Flow(f"m{i}", 0x100 + i, 8, 0.01) for i in range(10)]
    bus = Bus(1_000_000)
    exp, worst = expected_load(flows, bus), worst_case_load(flows, bus)
    assert worst == pytest.approx(10 * 135 / 1e6 / 0.01)
    assert 10 * 111 / 1e4 < exp < worst


def test_bad_flow_fields_are_named() -> None:
    with pytest.raises(ValueError, match="x.period"):
        Flow("x", 1, 8, 0)
    with pytest.raises(ValueError, match="x.n_bytes"):
        Flow("x", 1, 9, 0.01)
    with pytest.raises(ValueError, match="load_ceiling"):
        verdict([Flow("x", 1, 8, 0.01)], Bus(1e6), load_ceiling=1.5)


def test_largest_ok_binary_search() -> None:
    assert largest_ok(lambda x: x <= 37, 1, 100) == 37
    assert largest_ok(lambda x: x <= 500, 1, 100) == 100
    assert largest_ok(lambda x: False, 1, 100) is None
