"""The codec against the wiki's test vectors, plus property and fuzz tests."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bricard_hand_driver.feetech import codec
from bricard_hand_driver.feetech.codec import (
    Instruction,
    InstructionParser,
    StatusPacket,
    StatusParser,
)
from bricard_hand_driver.feetech.control_table import SCS_TABLE, STS, STS_TABLE, ByteOrder


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# -- notes section 1.1: every test vector ---------------------------------------------------------

def test_ping_vector() -> None:
    assert codec.ping(1) == h("FF FF 01 02 01 FB")
    assert codec.decode_status(h("FF FF 01 02 00 FC")) == StatusPacket(1, 0, b"")


def test_read_vector() -> None:
    assert codec.read(1, 0x38, 2) == h("FF FF 01 04 02 38 02 BE")
    reply = codec.decode_status(h("FF FF 01 04 00 18 05 DD"))
    assert codec.decode_value(STS.PRESENT_POSITION, reply.data) == 1304


def test_write_vector() -> None:
    data = (codec.encode_value(STS.GOAL_POSITION, 2048) + codec.encode_value(STS.GOAL_PWM, 0)
            + codec.encode_value(STS.GOAL_SPEED, 1000))
    assert codec.write(1, 0x2A, data) == h("FF FF 01 09 03 2A 00 08 00 00 E8 03 D5")


def test_broadcast_write_id_vector() -> None:
    assert codec.write(codec.BROADCAST_ID, 0x05, b"\x01") == h("FF FF FE 04 03 05 01 F4")


def test_reg_write_and_action_vectors() -> None:
    payload = h("00 08 00 00 E8 03")
    assert codec.reg_write(1, 0x2A, payload) == h("FF FF 01 09 04 2A 00 08 00 00 E8 03 D4")
    assert codec.action() == h("FF FF FE 02 05 FA")


def test_sync_write_vector() -> None:
    payload = h("00 08 00 00 E8 03")
    packet = codec.sync_write(0x2A, 6, {i: payload for i in (1, 2, 3, 4)})
    assert packet[:15] == h("FF FF FE 20 83 2A 06 01 00 08 00 00 E8 03 02")
    assert packet[-8:] == h("04 00 08 00 00 E8 03 58")
    assert len(packet) == 0x20 + 4
    address, chunks = codec.parse_sync_write(codec.decode_instruction(packet).params)
    assert address == 0x2A and chunks == {i: payload for i in (1, 2, 3, 4)}


def test_sync_read_vector() -> None:
    assert codec.sync_read(0x38, 8, [1, 2]) == h("FF FF FE 06 82 38 08 01 02 36")
    stream = h("FF FF 01 0A 00 00 08 00 00 00 00 79 1E 55"
               "FF FF 02 0A 00 FF 07 00 00 00 00 77 23 53")
    one, two = StatusParser().feed(stream)
    assert codec.decode_value(STS.PRESENT_POSITION, one.data[:2]) == 2048
    assert codec.decode_value(STS.PRESENT_POSITION, two.data[:2]) == 2047
    assert (one.data[6], one.data[7]) == (121, 30)
    assert (two.data[6], two.data[7]) == (119, 35)


def test_service_instruction_vectors() -> None:
    assert codec.reset(1) == h("FF FF 01 02 0A F2")
    assert codec.offset_calibration(1) == h("FF FF 01 02 0B F1")
    assert codec.offset_calibration(1, 1024) == h("FF FF 01 04 0B 00 04 EB")
    assert codec.recovery(1) == h("FF FF 01 02 06 F6")
    assert codec.backup(1) == h("FF FF 01 02 09 F3")
    assert codec.reboot(1) == h("FF FF 01 02 08 F4")
    assert Instruction.SYNC_READ == 0x82 and Instruction.SYNC_WRITE == 0x83


# -- validation --------------------------------------------------------------------------------

def test_out_of_range_names_field_and_range() -> None:
    with pytest.raises(ValueError, match=r"goal_position: 40000 is outside -32767\.\.32767"):
        codec.encode_value(STS.GOAL_POSITION, 40000)
    with pytest.raises(ValueError, match=r"position_offset: -2048 is outside -2047\.\.2047"):
        codec.encode_value(STS.POSITION_OFFSET, -2048)
    with pytest.raises(ValueError, match=r"torque_limit: 1001 is outside 0\.\.1000"):
        codec.encode_value(STS.TORQUE_LIMIT, 1001)
    with pytest.raises(ValueError, match="servo id 254"):
        codec.read(254, 0, 1)
    with pytest.raises(ValueError, match="twice"):
        codec.sync_read(56, 8, [1, 1])


def test_decode_rejects_bad_checksum() -> None:
    with pytest.raises(ValueError, match="checksum"):
        codec.decode_status(h("FF FF 01 02 00 FD"))


# -- property tests ----------------------------------------------------------------------------

SIGNED = [r for r in (*STS_TABLE, *SCS_TABLE) if r.sign_bit is not None]


@pytest.mark.parametrize("register", SIGNED, ids=lambda r: f"{r.name}@{r.address}")
def test_sign_bit_placement(register: codec.Register) -> None:
    lo, hi = register.value_range
    raw = codec.to_raw(register, lo)
    assert raw == (-lo) | (1 << register.sign_bit)  # direction bit, not two's complement
    assert codec.from_raw(register, 1 << register.sign_bit) == 0  # "negative zero"
    assert codec.to_raw(register, hi) == hi


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_signed_field_round_trips(data: st.DataObject) -> None:
    register = data.draw(st.sampled_from(SIGNED))
    lo, hi = register.value_range
    value = data.draw(st.integers(lo, hi))
    for order in ByteOrder:
        encoded = codec.encode_value(register, value, order)
        assert len(encoded) == register.size
        assert codec.decode_value(register, encoded, order) == value
    raw = codec.to_raw(register, value)
    assert bool(raw >> register.sign_bit & 1) == (value < 0)


@settings(max_examples=60, deadline=None)
@given(bit=st.integers(1, 15), data=st.data())
def test_sign_magnitude_round_trip(bit: int, data: st.DataObject) -> None:
    limit = (1 << bit) - 1
    value = data.draw(st.integers(-limit, limit))
    assert codec.decode_sign_magnitude(codec.encode_sign_magnitude(value, bit), bit) == value
    with pytest.raises(ValueError):
        codec.encode_sign_magnitude(limit + 1, bit)


status_packets = st.builds(
    StatusPacket,
    st.integers(0, codec.MAX_SERVO_ID),
    st.integers(0, 0x7F),
    st.binary(max_size=40),
)


@settings(max_examples=80, deadline=None)
@given(packet=status_packets)
def test_status_round_trip(packet: StatusPacket) -> None:
    assert codec.decode_status(packet.encode()) == packet
    assert StatusParser().feed(packet.encode()) == [packet]


@settings(max_examples=80, deadline=None)
@given(servo_id=st.integers(0, codec.BROADCAST_ID), code=st.sampled_from(list(Instruction)),
       params=st.binary(max_size=40))
def test_instruction_round_trip(servo_id: int, code: int, params: bytes) -> None:
    packet = codec.encode_packet(servo_id, code, params)
    assert InstructionParser().feed(packet) == [codec.InstructionPacket(servo_id, code, params)]


@settings(max_examples=40, deadline=None)
@given(goals=st.dictionaries(st.integers(0, 253), st.binary(min_size=3, max_size=3),
                             min_size=1, max_size=8))
def test_sync_write_round_trip(goals: dict[int, bytes]) -> None:
    packet = codec.sync_write(41, 3, goals)
    address, chunks = codec.parse_sync_write(codec.decode_instruction(packet).params)
    assert address == 41 and chunks == goals


# -- parser fuzzing ----------------------------------------------------------------------------

noise = st.binary(max_size=12)
noise_without_ff = st.binary(max_size=12).map(lambda b: b.replace(b"\xff", b"\x00"))


def _feed_chunks(parser: StatusParser, stream: bytes, cuts: list[int]) -> list[StatusPacket]:
    out: list[StatusPacket] = []
    last = 0
    for cut in sorted(c % (len(stream) + 1) for c in cuts):
        out += parser.feed(stream[last:cut])
        last = cut
    out += parser.feed(stream[last:])
    out += parser.feed(final=True)
    return out


@settings(max_examples=300, deadline=None)
@given(parts=st.lists(st.one_of(status_packets.map(lambda p: p.encode()), noise,
                                status_packets.map(lambda p: p.encode()[:-2])), max_size=8),
       cuts=st.lists(st.integers(0, 400), max_size=6))
def test_fuzz_never_raises_never_accepts_bad_checksum(parts: list[bytes], cuts: list[int]) -> None:
    stream = b"".join(parts)
    parser = StatusParser()
    packets = _feed_chunks(parser, stream, cuts)
    for packet in packets:
        encoded = packet.encode()
        assert encoded in stream  # a valid packet (own checksum) really was on the wire
        assert codec.checksum(encoded[2:-1]) == encoded[-1]
    assert parser.buffered <= 1


@settings(max_examples=200, deadline=None)
@given(packets=st.lists(status_packets, min_size=1, max_size=6),
       gaps=st.lists(noise_without_ff, min_size=7, max_size=7),
       cuts=st.lists(st.integers(0, 400), max_size=6))
def test_resync_recovers_every_packet(packets: list[StatusPacket], gaps: list[bytes],
                                      cuts: list[int]) -> None:
    stream = b"".join(g + p.encode() for g, p in zip(gaps, packets, strict=False)) + gaps[-1]
    assert _feed_chunks(StatusParser(), stream, cuts) == packets


@settings(max_examples=200, deadline=None)
@given(stream=st.binary(max_size=200), cuts=st.lists(st.integers(0, 400), max_size=6))
def test_chunking_does_not_change_result(stream: bytes, cuts: list[int]) -> None:
    one = StatusParser()
    whole = one.feed(stream) + one.feed(final=True)
    assert _feed_chunks(StatusParser(), stream, cuts) == whole


def test_corrupted_packet_is_counted_and_the_next_found() -> None:
    good = StatusPacket(2, 0, b"\x01\x02").encode()
    bad = bytearray(StatusPacket(1, 0, b"\x01\x02").encode())
    bad[5] ^= 0x10
    parser = StatusParser()
    assert parser.feed(bytes(bad) + good) == [StatusPacket(2, 0, b"\x01\x02")]
    assert parser.stats.checksum_errors == 1


def test_truncated_packet_then_good_one() -> None:
    good = StatusPacket(3, 0, b"\x10\x20\x30").encode()
    parser = StatusParser()
    found = parser.feed(good[:4] + good) + parser.feed(final=True)
    assert found == [StatusPacket(3, 0, b"\x10\x20\x30")]
