"""The wire format's codecs against hand-checked bytes, and round trips (hypothesis)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bricard_hand_driver.errors import ProtocolError
from bricard_hand_driver.sensor import protocol as p


def crc_reference(data: bytes) -> int:
    """Bit-by-bit CRC-16/CCITT-FALSE, written from the catalogue definition."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


# seq 1, t 2000 us, adc (100, 512, 1023), flags SAT2 -- fields worked out by hand:
# 01 00 | d0 07 00 00 | 64 00 | 00 02 | ff 03 | 04; CRC over 01 0d .. 04 = 0x094B
SAMPLE_BYTES = bytes.fromhex("a55a010d 0100 d0070000 6400 0002 ff03 04 094b")
SET_RATE_1000 = bytes.fromhex("a55a8102 e803 e854")
IDENTIFY = bytes.fromhex("a55a8200 60f5")
BANNER_DEFAULT = bytes.fromhex(
    "a55a021a 42484654 01 000100 03 0a 8813 10270000 f401 d0070000 0000 0000 6a95"
)
ACK_RATE_1000 = bytes.fromhex("a55a0408 81 00 e803 e8030000 ef70")


def test_crc_is_ccitt_false() -> None:
    assert p.crc16(b"123456789") == 0x29B1 == crc_reference(b"123456789")
    assert p.crc16(SAMPLE_BYTES[2:-2]) == crc_reference(SAMPLE_BYTES[2:-2]) == 0x094B
    assert p.crc16(SAMPLE_BYTES[2:]) == 0  # big-endian CRC: the residue is zero


@pytest.mark.parametrize(
    ("encoded", "expected"),
    [
        (p.encode_sample(p.SampleFrame(1, 2000, (100, 512, 1023), 0x04)), SAMPLE_BYTES),
        (p.encode_set_rate(1000), SET_RATE_1000),
        (p.encode_identify(), IDENTIFY),
        (p.encode_info(p.DeviceInfo(), banner=True), BANNER_DEFAULT),
        (p.encode_ack(p.AckFrame(0x81, p.AckStatus.OK, 1000, 1000)), ACK_RATE_1000),
    ],
    ids=["sample", "set_rate", "identify", "banner", "ack"],
)
def test_encoders_match_hand_checked_bytes(encoded: bytes, expected: bytes) -> None:
    assert encoded == expected


def test_decode_hand_checked_frames() -> None:
    assert p.decode_frame(SAMPLE_BYTES) == p.SampleFrame(1, 2000, (100, 512, 1023), 0x04)
    banner = p.decode_frame(BANNER_DEFAULT)
    assert isinstance(banner, p.BannerFrame)
    assert banner.info.r_fixed_ohm == 10_000 and banner.info.period_us == 2000
    assert p.decode_frame(ACK_RATE_1000) == p.AckFrame(0x81, p.AckStatus.OK, 1000, 1000)
    assert p.decode_frame(SET_RATE_1000) == p.CommandFrame(0x81, b"\xe8\x03")


def test_decode_rejects_bad_frames() -> None:
    bad_crc = SAMPLE_BYTES[:-1] + bytes([SAMPLE_BYTES[-1] ^ 1])
    for frame in (bad_crc, SAMPLE_BYTES[:-1], b"\x00" + SAMPLE_BYTES[1:]):
        with pytest.raises(ProtocolError):
            p.decode_frame(frame)
    wrong_len = p.encode_frame(p.FrameType.SAMPLE, bytes(12))
    with pytest.raises(ProtocolError, match="needs 13"):
        p.decode_frame(wrong_len)


def test_rate_arithmetic_matches_timer1() -> None:
    assert (p.period_ticks(500), p.period_us(500)) == (500, 2000)
    assert p.period_us(1000) == 1000 and p.period_us(10) == 100_000
    assert p.period_us(700) == 1428  # 357 ticks of 4 us: the board reports the real period
    assert p.period_ticks(p.MIN_RATE_HZ) <= 0xFFFF  # OCR1A is 16 bits


def test_sample_flags() -> None:
    assert p.sample_flags((0, 1019, 1020)) == p.SampleFlags.SAT2
    assert p.sample_flags((1023, 0, 0), overrun=True) == p.SampleFlags.SAT0 | p.SampleFlags.OVERRUN


def test_frame_rejects_out_of_range_fields() -> None:
    with pytest.raises(ValueError):
        p.SampleFrame(70000, 0, (0, 0, 0))
    with pytest.raises(ValueError):
        p.SampleFrame(0, 0, (0, 0))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        p.encode_set_rate(-1)


u16 = st.integers(0, 0xFFFF)
u8 = st.integers(0, 0xFF)


@given(u16, st.integers(0, 0xFFFFFFFF), st.tuples(u16, u16, u16), u8)
def test_sample_round_trip(seq: int, t_us: int, adc: tuple[int, int, int], flags: int) -> None:
    frame = p.SampleFrame(seq, t_us, adc, flags)
    data = p.encode_sample(frame)
    assert len(data) == p.SAMPLE_FRAME_LEN
    assert p.decode_frame(data) == frame


@given(st.builds(
    p.DeviceInfo,
    protocol_version=u8, firmware_version=st.tuples(u8, u8, u8), n_channels=u8, adc_bits=u8,
    vref_mv=u16, r_fixed_ohm=st.integers(0, 0xFFFFFFFF), rate_hz=u16,
    period_us=st.integers(0, 0xFFFFFFFF), overruns=u16, rx_errors=u16,
), st.booleans())
def test_info_round_trip(info: p.DeviceInfo, banner: bool) -> None:
    decoded = p.decode_frame(p.encode_info(info, banner=banner))
    assert decoded == (p.BannerFrame(info) if banner else p.InfoFrame(info))


@given(u8, st.sampled_from(list(p.AckStatus)), u16, st.integers(0, 0xFFFFFFFF))
def test_ack_round_trip(cmd: int, status: p.AckStatus, rate: int, period: int) -> None:
    ack = p.AckFrame(cmd, status, rate, period)
    assert p.decode_frame(p.encode_ack(ack)) == ack
