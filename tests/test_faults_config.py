"""Faults from config tables (scenario files): every fault type by name, clear errors."""

from __future__ import annotations

import pytest

from hil_sim.faults import (
    Babbler,
    FaultPlan,
    GilbertElliottLoss,
    IidLoss,
    Latency,
    NodeDropout,
    fault_from_dict,
)


def test_config_tables_build_the_same_faults_as_the_constructors() -> None:
    plan = FaultPlan.from_config([
        {"type": "iid_loss", "p": 0.3, "per_receiver": True, "channel": "arm"},
        {"type": "Latency", "latency_s": 0.01, "jitter_s": 0.005, "ids": [0x101, 0x102]},
        {"type": "gilbert_elliott_loss", "loss": 0.1, "mean_burst": 4},
        {"type": "babbler", "can_id": 0x50, "rate_hz": 1e4, "data": [1, 2], "start_s": 1.0,
         "end_s": 2.0},
        {"type": "node_dropout", "node": "MODULE_02", "start_s": 1.0, "end_s": 2.0},
    ], seed=5)
    assert plan.seed == 5
    assert plan.faults[0] == IidLoss(p=0.3, per_receiver=True, channel="arm")
    assert plan.faults[1] == Latency(latency_s=0.01, jitter_s=0.005,
                                     ids=frozenset({0x101, 0x102}))
    assert plan.faults[2] == GilbertElliottLoss.from_rate(0.1, 4)
    assert plan.faults[3] == Babbler(can_id=0x50, rate_hz=1e4, data=b"\x01\x02", start_s=1.0,
                                     end_s=2.0)
    assert plan.faults[4] == NodeDropout(node="MODULE_02", start_s=1.0, end_s=2.0)


@pytest.mark.parametrize(("table", "message"), [
    ({"type": "loss"}, r"faults\[0\]\.type: unknown fault 'loss'"),
    ({"p": 0.1}, r"faults\[0\]\.type"),
    ({"type": "iid_loss"}, r"faults\[0\]: IidLoss: .*'p'"),
    ({"type": "iid_loss", "p": 2}, r"faults\[0\]\.p: must be a probability"),
    ({"type": "iid_loss", "p": 0.1, "rate": 1}, r"faults\[0\]\.rate: not a field of IidLoss"),
    ({"type": "latency", "latency_s": -1}, r"faults\[0\]\.latency_s"),
    ({"type": "gilbert_elliott_loss", "loss": 0.1, "mean_burst": 0.2},
     r"faults\[0\]\.mean_burst"),
])
def test_bad_config_names_entry_and_field(table: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FaultPlan.from_config([table])


def test_non_table_inputs_are_rejected() -> None:
    with pytest.raises(ValueError, match="faults: must be a list"):
        FaultPlan.from_config("iid_loss")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="x: must be a table"):
        fault_from_dict(["iid_loss"], "x")  # type: ignore[arg-type]
