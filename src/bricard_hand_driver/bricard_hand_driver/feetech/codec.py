"""Feetech packet codec: pure functions and a chunk-fed stream parser; no I/O, no clock.

Wire format (WIKI ft-scs, Dynamixel-1.0 style)::

    instruction: FF FF | ID | LEN | INSTR | P1..PN | CHK
    status:      FF FF | ID | LEN | ERROR | D1..DN | CHK
    LEN = N + 2,  CHK = ~(ID + LEN + INSTR/ERROR + sum(P)) & 0xFF

Signed fields are sign-magnitude with a per-field sign bit (goal position bit 15, load bit
10, offset bit 11); :func:`encode_sign_magnitude` never produces two's complement.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from .control_table import ByteOrder, Register, error_names

HEADER = b"\xff\xff"
BROADCAST_ID = 0xFE
MAX_SERVO_ID = 0xFD
MAX_PACKET_LEN = 250  # largest packet (all bytes) the official SDKs send or accept
MAX_LEN_FIELD = MAX_PACKET_LEN - 4  # LEN counts everything after itself


class Instruction(enum.IntEnum):
    """Instruction codes (WIKI ft-scs 4)."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    RECOVERY = 0x06  # factory parameter restore (keeps ID); EEPROM must be unlocked
    REBOOT = 0x08  # no reply, about 1.8 s
    BACKUP = 0x09  # parameter backup; EEPROM must be unlocked
    RESET = 0x0A  # status reset (clears the multi-turn count)
    OFFSET_CALIBRATION = 0x0B  # current position becomes the middle (or a given value)
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83


@dataclass(frozen=True, slots=True)
class InstructionPacket:
    """A packet from the host; ``params`` excludes address/length framing bytes' meaning."""

    servo_id: int
    instruction: int
    params: bytes = b""

    def encode(self) -> bytes:
        return encode_packet(self.servo_id, self.instruction, self.params)


@dataclass(frozen=True, slots=True)
class StatusPacket:
    """A servo's reply: its ID, error byte and data."""

    servo_id: int
    error: int
    data: bytes = b""

    @property
    def error_names(self) -> tuple[str, ...]:
        return error_names(self.error)

    def encode(self) -> bytes:
        return encode_packet(self.servo_id, self.error, self.data)


def checksum(body: bytes | bytearray | memoryview) -> int:
    """``~sum & 0xFF`` over ID, LEN, INSTR/ERROR and the parameters (not the header)."""
    return ~sum(body) & 0xFF


def encode_packet(servo_id: int, code: int, params: bytes | bytearray = b"") -> bytes:
    """Frame ``params`` behind ``servo_id`` and an instruction (or error) ``code``."""
    if not 0 <= servo_id <= BROADCAST_ID:
        raise ValueError(f"servo id {servo_id} is outside 0..{BROADCAST_ID}")
    if not 0 <= code <= 0xFF:
        raise ValueError(f"instruction/error code {code} is outside 0..255")
    length = len(params) + 2
    if length > MAX_LEN_FIELD:
        raise ValueError(f"packet of {length + 4} bytes exceeds {MAX_PACKET_LEN}")
    body = bytes((servo_id, length, code)) + bytes(params)
    return HEADER + body + bytes((~sum(body) & 0xFF,))


# -- instruction builders ------------------------------------------------------------------

def _check_id(servo_id: int, *, broadcast: bool = False) -> None:
    top = BROADCAST_ID if broadcast else MAX_SERVO_ID
    if not 0 <= servo_id <= top:
        raise ValueError(f"servo id {servo_id} is outside 0..{top}")


def _check_byte(name: str, value: int) -> None:
    if not 0 <= value <= 0xFF:
        raise ValueError(f"{name} {value} is outside 0..255")


def ping(servo_id: int) -> bytes:
    _check_id(servo_id, broadcast=True)
    return encode_packet(servo_id, Instruction.PING)


def read(servo_id: int, address: int, length: int) -> bytes:
    _check_id(servo_id)
    _check_byte("address", address)
    if not 1 <= length <= MAX_LEN_FIELD - 2:
        raise ValueError(f"read length {length} is outside 1..{MAX_LEN_FIELD - 2}")
    return encode_packet(servo_id, Instruction.READ, bytes((address, length)))


def write(servo_id: int, address: int, data: bytes | bytearray) -> bytes:
    _check_id(servo_id, broadcast=True)
    _check_byte("address", address)
    if not data:
        raise ValueError("a WRITE needs at least one data byte")
    return encode_packet(servo_id, Instruction.WRITE, bytes((address,)) + bytes(data))


def reg_write(servo_id: int, address: int, data: bytes | bytearray) -> bytes:
    _check_id(servo_id, broadcast=True)
    _check_byte("address", address)
    if not data:
        raise ValueError("a REG WRITE needs at least one data byte")
    return encode_packet(servo_id, Instruction.REG_WRITE, bytes((address,)) + bytes(data))


def action(servo_id: int = BROADCAST_ID) -> bytes:
    _check_id(servo_id, broadcast=True)
    return encode_packet(servo_id, Instruction.ACTION)


def reboot(servo_id: int) -> bytes:
    _check_id(servo_id, broadcast=True)
    return encode_packet(servo_id, Instruction.REBOOT)


def reset(servo_id: int) -> bytes:
    _check_id(servo_id, broadcast=True)
    return encode_packet(servo_id, Instruction.RESET)


def recovery(servo_id: int) -> bytes:
    _check_id(servo_id, broadcast=True)
    return encode_packet(servo_id, Instruction.RECOVERY)


def backup(servo_id: int) -> bytes:
    _check_id(servo_id, broadcast=True)
    return encode_packet(servo_id, Instruction.BACKUP)


def offset_calibration(servo_id: int, position: int | None = None) -> bytes:
    """OFSCAL: the current position becomes the middle, or ``position`` (STS: little-endian)."""
    _check_id(servo_id, broadcast=True)
    if position is None:
        return encode_packet(servo_id, Instruction.OFFSET_CALIBRATION)
    if not 0 <= position <= 0xFFFF:
        raise ValueError(f"calibration position {position} is outside 0..65535")
    return encode_packet(servo_id, Instruction.OFFSET_CALIBRATION,
                         bytes((position & 0xFF, position >> 8)))


def sync_write(address: int, length: int, data: Mapping[int, bytes | bytearray]) -> bytes:
    """SYNC WRITE of ``length`` bytes at ``address`` to every servo in ``data`` (no reply)."""
    _check_byte("address", address)
    if not data:
        raise ValueError("a SYNC WRITE needs at least one servo")
    params = bytearray((address, length))
    for servo_id, chunk in data.items():
        _check_id(servo_id)
        if len(chunk) != length:
            raise ValueError(f"servo {servo_id}: {len(chunk)} bytes, SYNC WRITE length is {length}")
        params.append(servo_id)
        params += chunk
    return encode_packet(BROADCAST_ID, Instruction.SYNC_WRITE, params)


def sync_read(address: int, length: int, servo_ids: Sequence[int]) -> bytes:
    """SYNC READ (STS only): the servos answer one after another, in the order listed."""
    _check_byte("address", address)
    if not 1 <= length <= MAX_LEN_FIELD - 2:
        raise ValueError(f"sync read length {length} is outside 1..{MAX_LEN_FIELD - 2}")
    if not servo_ids:
        raise ValueError("a SYNC READ needs at least one servo")
    if len(set(servo_ids)) != len(servo_ids):
        raise ValueError(f"SYNC READ lists a servo twice: {list(servo_ids)}")
    for servo_id in servo_ids:
        _check_id(servo_id)
    return encode_packet(BROADCAST_ID, Instruction.SYNC_READ,
                         bytes((address, length)) + bytes(servo_ids))


# -- whole-packet decoding -----------------------------------------------------------------

def _split(packet: bytes | bytearray) -> tuple[int, int, bytes]:
    if len(packet) < 6 or packet[0] != 0xFF or packet[1] != 0xFF:
        raise ValueError(f"not a Feetech packet: {bytes(packet).hex(' ')}")
    length = packet[3]
    if length < 2 or len(packet) != length + 4:
        raise ValueError(f"LEN {length} does not match a {len(packet)}-byte packet")
    if checksum(packet[2:-1]) != packet[-1]:
        raise ValueError(f"bad checksum 0x{packet[-1]:02X}, expected "
                         f"0x{checksum(packet[2:-1]):02X}")
    return packet[2], packet[4], bytes(packet[5:-1])


def decode_status(packet: bytes | bytearray) -> StatusPacket:
    """One complete status packet; ValueError on framing, length or checksum errors."""
    servo_id, error, data = _split(packet)
    return StatusPacket(servo_id, error, data)


def decode_instruction(packet: bytes | bytearray) -> InstructionPacket:
    servo_id, instruction, params = _split(packet)
    return InstructionPacket(servo_id, instruction, params)


def parse_sync_write(params: bytes) -> tuple[int, dict[int, bytes]]:
    """Split a SYNC WRITE's params into (address, {id: data}); ValueError if malformed."""
    if len(params) < 2:
        raise ValueError("SYNC WRITE params too short")
    address, length = params[0], params[1]
    body = params[2:]
    step = length + 1
    if length == 0 or len(body) % step:
        raise ValueError(f"SYNC WRITE body of {len(body)} bytes is not a multiple of {step}")
    return address, {body[i]: body[i + 1:i + step] for i in range(0, len(body), step)}


# -- sign-magnitude and typed values ---------------------------------------------------------

def encode_sign_magnitude(value: int, sign_bit: int) -> int:
    """``value`` as magnitude bits plus a direction bit at ``sign_bit``."""
    limit = (1 << sign_bit) - 1
    magnitude = -value if value < 0 else value
    if magnitude > limit:
        raise ValueError(f"magnitude {magnitude} exceeds {limit} (sign bit {sign_bit})")
    return magnitude | (1 << sign_bit) if value < 0 else magnitude


def decode_sign_magnitude(raw: int, sign_bit: int) -> int:
    """Inverse of :func:`encode_sign_magnitude`; bits above the sign bit are ignored."""
    magnitude = raw & ((1 << sign_bit) - 1)
    return -magnitude if raw >> sign_bit & 1 else magnitude


def to_raw(register: Register, value: int) -> int:
    """The unsigned register content for ``value``; ValueError names the field and range."""
    lo, hi = register.value_range
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise ValueError(f"{register.name}: {value!r} is outside {lo}..{hi}")
    if register.sign_bit is None:
        return value
    return encode_sign_magnitude(value, register.sign_bit)


def from_raw(register: Register, raw: int) -> int:
    if register.sign_bit is None:
        return raw
    return decode_sign_magnitude(raw, register.sign_bit)


def encode_value(register: Register, value: int, order: ByteOrder = ByteOrder.LITTLE) -> bytes:
    """The bytes to WRITE for ``value`` into ``register``."""
    raw = to_raw(register, value)
    if register.size == 1:
        return bytes((raw,))
    return raw.to_bytes(2, "little" if order is ByteOrder.LITTLE else "big")


def decode_value(register: Register, data: bytes | bytearray,
                 order: ByteOrder = ByteOrder.LITTLE) -> int:
    """The value of ``register`` from exactly ``register.size`` bytes."""
    if len(data) != register.size:
        raise ValueError(f"{register.name}: expected {register.size} bytes, got {len(data)}")
    raw = int.from_bytes(data, "little" if order is ByteOrder.LITTLE else "big")
    return from_raw(register, raw)


def decode_block(registers: Iterable[Register], start: int, data: bytes | bytearray,
                 order: ByteOrder = ByteOrder.LITTLE) -> dict[Register, int]:
    """Decode every register that lies inside ``data`` read from address ``start``."""
    out: dict[Register, int] = {}
    for reg in registers:
        offset = reg.address - start
        if offset >= 0 and offset + reg.size <= len(data):
            out[reg] = decode_value(reg, data[offset:offset + reg.size], order)
    return out


# -- the stream parser ---------------------------------------------------------------------

@dataclass(slots=True)
class ParserStats:
    """What the parser threw away, so callers can count corruption."""

    packets: int = 0
    checksum_errors: int = 0
    bytes_discarded: int = 0


class _FrameParser:
    """Chunk-fed framer with a bounded buffer and resynchronisation on the next header.

    On a bad header field or a bad checksum it drops one byte and searches again, so a real
    packet that follows garbage (or a truncated packet) is never skipped.  It never raises
    on input; it never returns a packet whose checksum is wrong.
    """

    def __init__(self, max_len: int = MAX_LEN_FIELD) -> None:
        self._buf = bytearray()
        self.max_len = max_len
        self.exact_len: int | None = None  # when the caller knows LEN, a stricter resync
        self.stats = ParserStats()

    def reset(self) -> None:
        """Forget buffered bytes (e.g. before a new request)."""
        self.stats.bytes_discarded += len(self._buf)
        self._buf.clear()

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def _valid_head(self, servo_id: int, length: int, code: int) -> bool:
        raise NotImplementedError

    def feed_raw(self, data: bytes | bytearray = b"", *, final: bool = False
                 ) -> list[tuple[int, int, bytes]]:
        """Like ``feed`` but returns ``(id, instruction or error, params)`` tuples (hot loops)."""
        if data:
            self._buf += data
        return self._scan(final)

    def _scan(self, final: bool) -> list[tuple[int, int, bytes]]:
        buf = self._buf
        out: list[tuple[int, int, bytes]] = []
        stats = self.stats
        max_len = self.max_len
        exact = self.exact_len
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(HEADER, pos)
            if start < 0:
                keep = n - 1 if n and buf[-1] == 0xFF else n
                stats.bytes_discarded += keep - pos if keep > pos else 0
                pos = max(pos, keep)
                break
            stats.bytes_discarded += start - pos
            pos = start
            if n - pos < 5:
                if final:
                    stats.bytes_discarded += n - pos
                    pos = n
                break
            length = buf[pos + 3]
            if (length < 2 or length > max_len or (exact is not None and length != exact)
                    or not self._valid_head(buf[pos + 2], length, buf[pos + 4])):
                pos += 1
                stats.bytes_discarded += 1
                continue
            end = pos + 4 + length
            if end > n:
                if final:  # it will never complete: look for a packet inside it
                    pos += 1
                    stats.bytes_discarded += 1
                    continue
                break
            if ~sum(buf[pos + 2:end - 1]) & 0xFF != buf[end - 1]:
                stats.checksum_errors += 1
                stats.bytes_discarded += 1
                pos += 1
                continue
            out.append((buf[pos + 2], buf[pos + 4], bytes(buf[pos + 5:end - 1])))
            stats.packets += 1
            pos = end
        del buf[:pos]
        return out


class StatusParser(_FrameParser):
    """Finds status packets in bytes from the bus (rejects ID > 0xFD and ERROR > 0x7F)."""

    def _valid_head(self, servo_id: int, length: int, code: int) -> bool:
        return servo_id <= MAX_SERVO_ID and code <= 0x7F

    def feed(self, data: bytes | bytearray = b"", *, final: bool = False) -> list[StatusPacket]:
        """Add ``data``; return every complete, valid status packet found, in order.

        ``final=True`` says no more bytes will come (deadline passed): a partial packet is
        then searched for packets inside it instead of being waited for.
        """
        if data:
            self._buf += data
        return [StatusPacket(i, c, d) for i, c, d in self._scan(final)]


class InstructionParser(_FrameParser):
    """Finds instruction packets in bytes from the host (the simulator's side)."""

    def _valid_head(self, servo_id: int, length: int, code: int) -> bool:
        return servo_id <= BROADCAST_ID

    def feed(self, data: bytes | bytearray = b"", *, final: bool = False
             ) -> list[InstructionPacket]:
        if data:
            self._buf += data
        return [InstructionPacket(i, c, d) for i, c, d in self._scan(final)]
