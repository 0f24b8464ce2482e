"""The fingertip sensor board's wire format: constants, frame codecs and the CRC (pure).

This module is the Python half of ``firmware/PROTOCOL.md``; the sketch
(``firmware/bricard_fingertips/bricard_fingertips.ino``) is the C half and the simulated board
encodes its bytes with the functions here, so the three cannot drift apart without a test
noticing (``test/firmware/test_sketch.py`` compiles the sketch's codec on the host and
compares bytes).

Every frame, in both directions::

    A5 5A | TYPE u8 | LEN u8 | PAYLOAD[LEN] | CRC16 (big-endian)

with CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, no final xor) over
``TYPE LEN PAYLOAD``.  Multi-byte payload fields are little-endian (AVR native); only the
CRC is big-endian, so that running the CRC over ``TYPE..CRC`` yields 0.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag

from ..errors import ProtocolError

# -- link ----------------------------------------------------------------------------------------
BAUD = 1_000_000
"""1 Mbaud: UBRR0 = 1 with U2X at 16 MHz gives exactly 1 000 000 baud (0.0 % error)."""

PROTOCOL_VERSION = 1
FIRMWARE_VERSION = (0, 1, 0)
MAGIC = b"BHFT"  # Bricard Hand FingerTips, first bytes of the banner/info payload

SYNC = b"\xa5\x5a"
SYNC0, SYNC1 = SYNC
HEADER_LEN = 4  # sync (2) + type + len
CRC_LEN = 2
OVERHEAD = HEADER_LEN + CRC_LEN
MAX_PAYLOAD = 32
"""Longest payload the host accepts for any frame type (bounds the resync look-ahead)."""
CMD_MAX_PAYLOAD = 8
"""Longest command payload the board's receiver buffers; longer frames are dropped."""

# -- board constants the host needs --------------------------------------------------------------
N_CHANNELS = 3
ADC_BITS = 10
ADC_MAX = (1 << ADC_BITS) - 1
ADC_SAT_COUNTS = 1020
"""A channel at or above this count is flagged saturated: only a short circuit gets there."""
VREF_MV = 5000  # AVcc reference, ratiometric with the divider supply
R_FIXED_OHM = 10_000
"""The divider's fixed resistor (pin to GND) the firmware was built for, sent in the banner."""

DEFAULT_RATE_HZ = 500
MIN_RATE_HZ = 10
MAX_RATE_HZ = 1000
TIMER_TICK_US = 4  # Timer1 with prescaler 64 at 16 MHz
TIMER_TICKS_PER_S = 1_000_000 // TIMER_TICK_US
ADC_CONVERSION_US = 104  # 13 ADC clocks at 16 MHz / 128
CONVERSIONS_PER_SAMPLE = 2 * N_CHANNELS  # the first conversion after a mux switch is discarded
SAMPLE_READY_US = ADC_CONVERSION_US * CONVERSIONS_PER_SAMPLE
"""Time from the timer tick to the frame being ready to send (the six conversions)."""
TX_BUFFER_BYTES = 63  # HardwareSerial's 64-byte ring holds 63


class FrameType(IntEnum):
    """The TYPE byte.  Board-to-host types are < 0x80, host-to-board commands >= 0x80."""

    SAMPLE = 0x01
    BANNER = 0x02
    INFO = 0x03
    ACK = 0x04
    SET_RATE = 0x81
    IDENTIFY = 0x82


class SampleFlags(IntFlag):
    """Bits of a sample frame's flags byte."""

    SAT0 = 0x01
    SAT1 = 0x02
    SAT2 = 0x04
    OVERRUN = 0x08
    """The board dropped at least one sample slot since the previous frame it sent."""


SAT_BITS = (SampleFlags.SAT0, SampleFlags.SAT1, SampleFlags.SAT2)


class AckStatus(IntEnum):
    OK = 0
    BAD_LENGTH = 1
    BAD_VALUE = 2
    UNKNOWN_COMMAND = 3


_SAMPLE = struct.Struct("<HI3HB")
_INFO = struct.Struct("<4sBBBBBBHIHIHH")
_ACK = struct.Struct("<BBHI")
_U16 = struct.Struct("<H")

PAYLOAD_LEN: dict[int, int] = {
    FrameType.SAMPLE: _SAMPLE.size,  # 13
    FrameType.BANNER: _INFO.size,  # 26
    FrameType.INFO: _INFO.size,
    FrameType.ACK: _ACK.size,  # 8
    FrameType.SET_RATE: _U16.size,
    FrameType.IDENTIFY: 0,
}
"""The only valid LEN of each known type."""
SAMPLE_FRAME_LEN = OVERHEAD + _SAMPLE.size  # 19 bytes on the wire
INFO_FRAME_LEN = OVERHEAD + _INFO.size  # 32


def crc16(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE; ``crc16(b"123456789") == 0x29B1``.

    ``binascii.crc_hqx`` is the same MSB-first 0x1021 CRC (in C); avr-libc's counterpart is
    ``_crc_xmodem_update`` (its ``_crc_ccitt_update`` is the reflected variant: not this one).
    """
    return binascii.crc_hqx(data, crc)


def period_ticks(rate_hz: int) -> int:
    """Timer1 ticks per sample slot for ``rate_hz``, rounded as the firmware rounds."""
    return (TIMER_TICKS_PER_S + rate_hz // 2) // rate_hz


def period_us(rate_hz: int) -> int:
    """The sample period in microseconds the board really uses for ``rate_hz``."""
    return period_ticks(rate_hz) * TIMER_TICK_US


def wire_bytes_per_s(rate_hz: float, frame_len: int = SAMPLE_FRAME_LEN) -> float:
    return rate_hz * frame_len


# -- decoded frames -----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class SampleFrame:
    """One sample slot: three raw ADC readings taken at board time ``t_us``."""

    seq: int
    t_us: int
    adc: tuple[int, int, int]
    flags: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.seq <= 0xFFFF:
            raise ValueError(f"seq {self.seq} is not a u16")
        if not 0 <= self.t_us <= 0xFFFFFFFF:
            raise ValueError(f"t_us {self.t_us} is not a u32")
        adc = self.adc  # min/max, not all(): a thousand frames a second pass through here
        if len(adc) != N_CHANNELS or min(adc) < 0 or max(adc) > 0xFFFF:
            raise ValueError(f"adc {self.adc} is not {N_CHANNELS} u16 values")
        if not 0 <= self.flags <= 0xFF:
            raise ValueError(f"flags {self.flags} is not a u8")

    @property
    def overrun(self) -> bool:
        return bool(self.flags & SampleFlags.OVERRUN)

    def saturated(self, channel: int) -> bool:
        return bool(self.flags & SAT_BITS[channel])


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """What the board says about itself in its boot banner and in its identify reply."""

    protocol_version: int = PROTOCOL_VERSION
    firmware_version: tuple[int, int, int] = FIRMWARE_VERSION
    n_channels: int = N_CHANNELS
    adc_bits: int = ADC_BITS
    vref_mv: int = VREF_MV
    r_fixed_ohm: int = R_FIXED_OHM
    rate_hz: int = DEFAULT_RATE_HZ
    period_us: int = period_us(DEFAULT_RATE_HZ)
    overruns: int = 0  # sample slots the board dropped since boot (u16, wraps)
    rx_errors: int = 0  # command frames it rejected since boot (u16, wraps)
    magic: bytes = MAGIC


@dataclass(frozen=True, slots=True)
class BannerFrame:
    """Sent once at boot, before the first sample: a reset happened, trust starts here."""

    info: DeviceInfo


@dataclass(frozen=True, slots=True)
class InfoFrame:
    """The reply to IDENTIFY: the same fields as the banner, without a reset."""

    info: DeviceInfo


@dataclass(frozen=True, slots=True)
class AckFrame:
    """The reply to a command other than IDENTIFY: its status and the rate now configured."""

    command: int
    status: AckStatus
    rate_hz: int
    period_us: int


@dataclass(frozen=True, slots=True)
class UnknownFrame:
    """A frame with a valid CRC and a type this host does not know (a newer firmware)."""

    type: int
    payload: bytes


@dataclass(frozen=True, slots=True)
class CommandFrame:
    """A host-to-board frame (seen when decoding the host side, e.g. in the simulator)."""

    type: int
    payload: bytes


Frame = SampleFrame | BannerFrame | InfoFrame | AckFrame | UnknownFrame | CommandFrame


# -- encoding -----------------------------------------------------------------------------------
def encode_frame(frame_type: int, payload: bytes = b"") -> bytes:
    """Wrap ``payload`` in sync, type, length and CRC."""
    if not 0 <= frame_type <= 0xFF:
        raise ValueError(f"frame type {frame_type} is not a u8")
    if len(payload) > 0xFF:
        raise ValueError(f"payload of {len(payload)} bytes does not fit the length byte")
    body = bytes((frame_type, len(payload))) + payload
    return SYNC + body + crc16(body).to_bytes(2, "big")


def encode_sample(frame: SampleFrame) -> bytes:
    payload = _SAMPLE.pack(frame.seq, frame.t_us, *frame.adc, frame.flags)
    return encode_frame(FrameType.SAMPLE, payload)


def encode_info(info: DeviceInfo, *, banner: bool) -> bytes:
    major, minor, patch = info.firmware_version
    payload = _INFO.pack(
        info.magic,
        info.protocol_version,
        major,
        minor,
        patch,
        info.n_channels,
        info.adc_bits,
        info.vref_mv,
        info.r_fixed_ohm,
        info.rate_hz,
        info.period_us,
        info.overruns & 0xFFFF,
        info.rx_errors & 0xFFFF,
    )
    return encode_frame(FrameType.BANNER if banner else FrameType.INFO, payload)


def encode_ack(ack: AckFrame) -> bytes:
    payload = _ACK.pack(ack.command, int(ack.status), ack.rate_hz, ack.period_us)
    return encode_frame(FrameType.ACK, payload)


def encode_set_rate(rate_hz: int) -> bytes:
    """Host command: sample at ``rate_hz`` from the next slot on (the board ACKs it)."""
    if not 0 <= rate_hz <= 0xFFFF:
        raise ValueError(f"rate {rate_hz} Hz is not a u16")
    return encode_frame(FrameType.SET_RATE, _U16.pack(rate_hz))


def encode_identify() -> bytes:
    """Host command: reply with an INFO frame (the banner's fields, current rate)."""
    return encode_frame(FrameType.IDENTIFY)


def sample_flags(adc: tuple[int, int, int] | list[int], *, overrun: bool = False) -> int:
    """The flags byte the firmware computes for these readings."""
    flags = SampleFlags.OVERRUN if overrun else 0
    for channel, value in enumerate(adc):
        if value >= ADC_SAT_COUNTS:
            flags |= SAT_BITS[channel]
    return int(flags)


# -- decoding -----------------------------------------------------------------------------------
def decode_payload(frame_type: int, payload: bytes) -> Frame:
    """Decode a CRC-checked payload; raise :class:`ProtocolError` if its length is wrong."""
    expected = PAYLOAD_LEN.get(frame_type)
    if expected is not None and len(payload) != expected:
        raise ProtocolError(
            f"frame type 0x{frame_type:02X} needs {expected} payload bytes, got {len(payload)}"
        )
    if frame_type == FrameType.SAMPLE:
        seq, t_us, a0, a1, a2, flags = _SAMPLE.unpack(payload)
        return SampleFrame(seq, t_us, (a0, a1, a2), flags)
    if frame_type in (FrameType.BANNER, FrameType.INFO):
        (magic, proto, major, minor, patch, n_ch, bits, vref, r_fixed, rate, period, ovr, rxe) = (
            _INFO.unpack(payload)
        )
        info = DeviceInfo(
            proto, (major, minor, patch), n_ch, bits, vref, r_fixed, rate, period, ovr, rxe, magic
        )
        return BannerFrame(info) if frame_type == FrameType.BANNER else InfoFrame(info)
    if frame_type == FrameType.ACK:
        command, status, rate, period = _ACK.unpack(payload)
        try:
            status_enum = AckStatus(status)
        except ValueError as exc:
            raise ProtocolError(f"ACK with unknown status {status}") from exc
        return AckFrame(command, status_enum, rate, period)
    if frame_type >= 0x80:
        return CommandFrame(frame_type, bytes(payload))
    return UnknownFrame(frame_type, bytes(payload))


def decode_frame(data: bytes) -> Frame:
    """Decode exactly one complete frame (for tests and tools; streams use the parser)."""
    if len(data) < OVERHEAD or data[:2] != SYNC:
        raise ProtocolError(f"not a frame: {data[:8].hex(' ')}")
    length = data[3]
    if len(data) != OVERHEAD + length:
        raise ProtocolError(f"frame says {length} payload bytes, has {len(data) - OVERHEAD}")
    if crc16(data[2:]) != 0:
        raise ProtocolError(f"CRC mismatch in {data.hex(' ')}")
    return decode_payload(data[2], data[HEADER_LEN : HEADER_LEN + length])
