"""Frame bit lengths: worst case, exact stuffing on hand-checked frames, CAN FD lengths."""

from __future__ import annotations

import random

import bitlen_oracle as oracle
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.bus import bitlen


def _s(groups: str) -> list[int]:
    """Bit string written in readable groups -> list of bits."""
    return [int(c) for c in groups if c in "01"]


@pytest.mark.parametrize("n", range(9))
def test_worst_case_is_55_plus_10n_for_11_bit_ids(n: int) -> None:
    assert bitlen.worst_case_bits(n) == 55 + 10 * n
    assert bitlen.worst_case_bits(n, extended=True) == 80 + 10 * n


def test_all_zero_frame_hand_checked() -> None:
    # ID 0x000, DLC 0: SOF..DLC = 19 dominant bits, CRC-15 of all zeros (init 0) = 0 -> 34 zeros.
    raw = oracle.classic_bits(0x000, b"")
    assert raw == [0] * 34
    # a recessive stuff bit after every 5 zeros: 6 groups of 5, then the last 4 zeros
    expected = _s("00000 1 00000 1 00000 1 00000 1 00000 1 00000 1 0000")
    assert oracle.stuff(raw) == expected
    assert bitlen.frame_length(0x000, b"").total_bits == 34 + 6 + 13


def test_frame_0x0f0_hand_checked() -> None:
    # SOF | ID 0x0F0 | RTR IDE r0 | DLC 2 | 0x00 0xFF | CRC-15 0x66C8
    # (the CRC was cross-checked with crccheck's Crc15Can over the bits left-padded to bytes)
    raw = _s("0 | 00011110000 | 000 | 0010 | 00000000 11111111 | 110011011001000")
    assert oracle.classic_bits(0x0F0, bytes([0x00, 0xFF])) == raw
    assert oracle.crc15(raw[:-15]) == 0x66C8
    # runs: 0000 1111, then 9 zeros -> stuff 1 after 5; DLC '1', then 9 zeros -> stuff 1 after 5;
    # then 10 ones (8 data + 2 CRC) -> a stuff 0 after each 5; CRC rest without runs of 5:
    # 50 bits + 4 stuff bits.
    stuffed = _s("0000 1111 00000 1 0000 1 00000 1 0000 11111 0 11111 0 0011011001000")
    assert oracle.stuff(raw) == stuffed
    length = bitlen.frame_length(0x0F0, bytes([0x00, 0xFF]))
    assert (length.stuff_bits, length.total_bits) == (4, 50 + 4 + 13)


def test_frame_0x7ff_stuff_bits_inside_identifier() -> None:
    # SOF 0 then eleven ones: the stuff 0 after the 5th one starts a new run
    raw = oracle.classic_bits(0x7FF, b"\x00")
    assert raw[:12] == _s("0 11111111111")
    assert oracle.stuff(raw)[:14] == _s("0 11111 0 11111 0 1")


def test_extended_frame_layout() -> None:
    raw = oracle.classic_bits(0x1ABCDE12, b"\x01", extended=True)
    assert len(raw) == 54 + 8
    assert raw[12:14] == [1, 1]  # SRR, IDE recessive
    assert raw[32:35] == [0, 0, 0]  # RTR r1 r0
    ident = raw[1:12] + raw[14:32]
    assert int("".join(map(str, ident)), 2) == 0x1ABCDE12


def test_remote_frame_has_dlc_but_no_data() -> None:
    raw = oracle.classic_bits(0x100, b"", remote=True, dlc=8)
    assert len(raw) == 34 and raw[12] == 1 and raw[15:19] == [1, 0, 0, 0]
    with pytest.raises(ValueError, match="data"):
        oracle.classic_bits(0x100, b"\x00", remote=True)


@settings(max_examples=300, deadline=None)
@given(
    extended=st.booleans(),
    ident=st.integers(0, (1 << 29) - 1),
    data=st.binary(min_size=0, max_size=8),
)
def test_exact_never_above_worst_case(extended: bool, ident: int, data: bytes) -> None:
    cid = ident if extended else ident & 0x7FF
    exact = bitlen.frame_length(cid, data, extended=extended).total_bits
    unstuffed = (54 if extended else 34) + 8 * len(data) + 13
    assert unstuffed <= exact <= bitlen.worst_case_bits(len(data), extended=extended)


def test_brs_of_an_extended_fd_frame_is_sent_at_the_nominal_rate() -> None:
    # SOF ID[11] SRR IDE ID[18] RRS FDF res BRS: 36 bits at the arbitration rate, as the 17 of
    # a base frame are; the bits before BRS (and BRS itself) never switch
    data = bytes([0x55] * 8)
    for cid in (0x0AAAAAAA, 0x15555555, 0x1F0F0F0F):
        raw = bitlen.fd_bits(cid, data, extended=True, brs=True)
        assert raw[35] == 1  # BRS
        nominal_raw = raw[:36]
        exact = bitlen.frame_length(cid, data, extended=True, fd=True, brs=True)
        stuffed_head = oracle.stuff(nominal_raw)
        assert exact.nominal_bits == len(stuffed_head) + 13
        assert exact == oracle.frame_length_reference(cid, data, extended=True, fd=True, brs=True)
    worst = bitlen.worst_case_length(8, extended=True, fd=True, brs=True)
    assert worst.nominal_bits == 36 + (36 - 1) // 4 + 13


@pytest.mark.parametrize("n", bitlen.FD_LENGTHS)
def test_fd_lengths_without_stuffing(n: int) -> None:
    # ID 0x555 and 0x55 bytes alternate, and with BRS = 1 no control field has 5 equal bits
    # (for n = 0, res BRS ESI DLC = 0 1 0 0000 ends in 5 zeros: served by the fixed stuff bit)
    data = bytes([0x55] * n)
    crc = 17 if n <= 16 else 21
    fixed = 4 + crc + (6 if crc == 17 else 7)  # stuff count, CRC, fixed stuff bits
    switched = bitlen.frame_length(0x555, data, fd=True, brs=True)
    assert switched.stuff_bits == 0
    assert switched.total_bits == 22 + 8 * n + fixed + 13
    if n >= 8:  # DLC starts with 1: BRS = 0 adds no run of 5 either
        assert bitlen.frame_length(0x555, data, fd=True).total_bits == switched.total_bits
    assert switched.nominal_bits == 17 + 13  # SOF..BRS and CRC delimiter..IFS
    assert switched.data_bits == 5 + 8 * n + fixed  # ESI, DLC, data, stuff count + CRC
    assert switched.duration(500e3, 2e6) == pytest.approx(30 / 500e3 + switched.data_bits / 2e6)


def test_fd_crc_width_switches_above_16_bytes() -> None:
    assert [bitlen.fd_crc_width(n) for n in (8, 16, 20, 64)] == [17, 17, 21, 21]
    assert bitlen.fd_fixed_field_bits(16) == 27 and bitlen.fd_fixed_field_bits(20) == 32


def test_fd_no_dynamic_stuff_bit_after_last_data_bit() -> None:
    # the last five data bits are zeros: classic inserts a stuff bit there (before the CRC);
    # in FD the first fixed stuff bit takes its place
    raw = bitlen.fd_bits(0x555, bytes([0x55, 0x60]), brs=True)
    assert raw[-6:] == [1, 0, 0, 0, 0, 0] and oracle.count_stuff_bits(raw) == 1
    assert bitlen.frame_length(0x555, bytes([0x55, 0x60]), fd=True, brs=True).stuff_bits == 0
    assert bitlen.frame_length(0x555, bytes([0x55, 0x60])).stuff_bits >= 1


def test_fd_rejects_invalid_length_and_remote() -> None:
    with pytest.raises(ValueError, match="data: 9 bytes"):
        bitlen.frame_length(0x1, bytes(9), fd=True)
    with pytest.raises(ValueError, match="remote"):
        bitlen.frame_length(0x1, b"", fd=True, remote=True)
    with pytest.raises(ValueError, match="can_id"):
        bitlen.frame_length(0x800, b"")
    with pytest.raises(ValueError, match="data_bitrate"):
        bitlen.frame_length(0x1, bytes(8), fd=True, brs=True).duration(1e6)


@settings(max_examples=200, deadline=None)
@given(
    extended=st.booleans(),
    ident=st.integers(0, (1 << 29) - 1),
    n=st.sampled_from(bitlen.FD_LENGTHS),
    seed=st.integers(0, 2**32 - 1),
    brs=st.booleans(),
)
def test_fd_exact_never_above_worst_case(
    extended: bool, ident: int, n: int, seed: int, brs: bool
) -> None:
    cid = ident if extended else ident & 0x7FF
    data = random.Random(seed).randbytes(n)
    exact = bitlen.frame_length(cid, data, extended=extended, fd=True, brs=brs)
    worst = bitlen.worst_case_length(n, extended=extended, fd=True, brs=brs)
    assert exact.nominal_bits <= worst.nominal_bits
    assert exact.data_bits <= worst.data_bits


def test_expected_length_matches_random_payload_mean() -> None:
    rng = random.Random(7)
    lengths = [bitlen.frame_length(0x101, rng.randbytes(8)).total_bits for _ in range(4000)]
    mean = sum(lengths) / len(lengths)
    assert bitlen.expected_length(0x101, 8) == pytest.approx(mean, abs=0.15)
    assert 111 < bitlen.expected_length(0x101, 8) < bitlen.worst_case_bits(8)


def test_message_length_reads_python_can_messages() -> None:
    can = pytest.importorskip("can")
    msg = can.Message(arbitration_id=0x0F0, data=bytes([0x00, 0xFF]), is_extended_id=False)
    assert bitlen.message_length(msg).total_bits == 67
    fd = can.Message(
        arbitration_id=0x555,
        data=bytes([0x55] * 8),
        is_fd=True,
        bitrate_switch=True,
        is_extended_id=False,
    )
    assert bitlen.message_length(fd).data_bits == 5 + 64 + 27


@settings(max_examples=400, deadline=None)
@given(
    fd=st.booleans(),
    extended=st.booleans(),
    ident=st.integers(0, (1 << 29) - 1),
    n_index=st.integers(0, len(bitlen.FD_LENGTHS) - 1),
    fill=st.sampled_from([None, 0x00, 0xFF, 0x0F, 0x1F, 0xE0]),
    seed=st.integers(0, 2**32 - 1),
    brs=st.booleans(),
)
def test_fast_length_equals_bit_by_bit_reference(
    fd: bool, extended: bool, ident: int, n_index: int, fill: int | None, seed: int, brs: bool
) -> None:
    cid = ident if extended else ident & 0x7FF
    n = bitlen.FD_LENGTHS[n_index] if fd else n_index % 9
    data = random.Random(seed).randbytes(n) if fill is None else bytes([fill] * n)
    brs = brs and fd
    kwargs = {"extended": extended, "fd": fd, "brs": brs}
    assert bitlen.frame_length(cid, data, **kwargs) == oracle.frame_length_reference(
        cid, data, **kwargs
    )


@pytest.mark.parametrize("dlc", range(16))
def test_remote_frames_fast_equals_reference(dlc: int) -> None:
    for cid in (0x000, 0x555, 0x7FF):
        fast = bitlen.frame_length(cid, b"", remote=True, dlc=dlc)
        assert fast == oracle.frame_length_reference(cid, b"", remote=True, dlc=dlc)
