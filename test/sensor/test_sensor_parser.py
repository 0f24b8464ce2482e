"""Stream parser: resync, CRC, every split, noise, sequence tracking, loss accounting."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bricard_hand_driver.sensor import protocol as p
from bricard_hand_driver.sensor.parser import (
    FrameDecoder,
    ParsedSample,
    ParserStats,
    StreamParser,
)

BANNER = p.encode_info(p.DeviceInfo(), banner=True)
INFO = p.encode_info(p.DeviceInfo(), banner=False)


def sample(k: int, period_us: int = 2000, flags: int = 0) -> p.SampleFrame:
    """Frame ``k`` of a boot: content is a known function of k, so a wrong one shows."""
    adc = ((k * 7) % 1024, (k * 13 + 5) % 1024, (k * 29 + 11) % 1024)
    return p.SampleFrame(k & 0xFFFF, ((k + 1) * period_us) & 0xFFFFFFFF, adc, flags)


def frames(ks: range | list[int]) -> bytes:
    return b"".join(p.encode_sample(sample(k)) for k in ks)


def samples_of(out: list) -> list[ParsedSample]:
    return [x for x in out if isinstance(x, ParsedSample)]


def check_invariant(parser: StreamParser) -> None:
    s = parser.stats
    assert s.bytes_in == s.bytes_framed + s.bytes_skipped + parser.decoder.buffered


def test_fixture_stream_decodes() -> None:
    parser = StreamParser()
    stream = BANNER + frames(range(3)) + p.encode_ack(p.AckFrame(0x81, p.AckStatus.OK, 500, 2000))
    out = parser.feed(stream)
    assert isinstance(out[0], p.BannerFrame)
    got = samples_of(out)
    assert [(s.seq, s.t_us, s.adc) for s in got] == [
        (0, 2000, (0, 5, 11)), (1, 4000, (7, 18, 40)), (2, 6000, (14, 31, 69))
    ]
    assert isinstance(out[-1], p.AckFrame)
    assert parser.stats.lost == parser.stats.crc_errors == parser.stats.bytes_skipped == 0
    check_invariant(parser)


def test_split_at_every_offset() -> None:
    stream = BANNER + frames(range(4)) + INFO
    whole = StreamParser().feed(stream)
    for cut in range(len(stream) + 1):
        parser = StreamParser()
        out = parser.feed(stream[:cut]) + parser.feed(stream[cut:])
        assert out == whole, cut
        check_invariant(parser)
    parser = StreamParser()
    out = [x for b in stream for x in parser.feed(bytes([b]))]
    assert out == whole


def test_two_cuts_everywhere_in_one_frame() -> None:
    frame = p.encode_sample(sample(0))
    for i in range(len(frame)):
        for j in range(i, len(frame)):
            parser = StreamParser(require_handshake=False)
            out = parser.feed(frame[:i]) + parser.feed(frame[i:j]) + parser.feed(frame[j:])
            assert [s.adc for s in samples_of(out)] == [sample(0).adc]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.binary(max_size=40), min_size=6, max_size=6), st.data())
def test_noise_between_frames_and_random_chunks(noise: list[bytes], data: st.DataObject) -> None:
    stream = BANNER
    for k in range(5):
        stream += noise[k] + p.encode_sample(sample(k))
    stream += noise[5] + p.encode_sample(sample(5))
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    parser = StreamParser()
    out = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out += parser.feed(stream[a:b])
    got = samples_of(out)
    assert [s.seq for s in got] == list(range(6))
    assert all(s.adc == sample(s.seq).adc for s in got)
    assert parser.stats.lost == 0
    check_invariant(parser)


def test_truncated_frame_then_valid_one() -> None:
    parser = StreamParser(require_handshake=False)
    chopped = p.encode_sample(sample(0))[:11]
    out = parser.feed(chopped + p.encode_sample(sample(1)))
    assert [s.seq for s in samples_of(out)] == [1]
    assert parser.stats.crc_errors == 1
    assert parser.stats.bytes_skipped == len(chopped)
    check_invariant(parser)


def test_nothing_trusted_before_banner_or_info() -> None:
    parser = StreamParser()
    assert samples_of(parser.feed(frames(range(5)))) == []
    assert parser.stats.untrusted_samples == 5
    out = parser.feed(INFO + frames(range(5, 7)))
    got = samples_of(out)
    assert [s.seq for s in got] == [5, 6]
    assert got[0].lost_before == 0  # joined a running board: no loss claimed


def test_gap_counts_lost_frames() -> None:
    parser = StreamParser()
    out = samples_of(parser.feed(BANNER + frames([0, 1, 5, 6])))
    assert [s.lost_before for s in out] == [0, 0, 3, 0]
    assert parser.stats.lost == 3


def test_first_frames_after_banner_missing() -> None:
    parser = StreamParser()
    out = samples_of(parser.feed(BANNER + frames([2, 3])))
    assert out[0].lost_before == 2 and parser.stats.lost == 2


def test_overrun_flag_attributes_loss_to_board() -> None:
    parser = StreamParser()
    stream = BANNER + frames([0]) + p.encode_sample(sample(4, flags=p.SampleFlags.OVERRUN))
    parser.feed(stream)
    assert parser.stats.lost == 3 and parser.stats.lost_on_board == 3
    assert parser.stats.overrun_flags == 1


def test_duplicate_dropped() -> None:
    parser = StreamParser()
    out = samples_of(parser.feed(BANNER + frames([0, 1, 1, 2])))
    assert [s.seq for s in out] == [0, 1, 2]
    assert parser.stats.duplicates == 1 and parser.stats.resets == 0


def test_reorder_detected_and_not_lost() -> None:
    parser = StreamParser()
    out = samples_of(parser.feed(BANNER + frames([0, 2, 1, 3])))
    assert [(s.seq, s.late) for s in out] == [(0, False), (2, False), (1, True), (3, False)]
    assert out[2].board_time_us == 4000
    assert parser.stats.reordered == 1 and parser.stats.lost == 0 and parser.stats.resets == 0


def test_reset_by_banner() -> None:
    parser = StreamParser()
    first = samples_of(parser.feed(BANNER + frames(range(100))))
    second = samples_of(parser.feed(BANNER + frames(range(3))))
    assert parser.stats.resets == 1 and parser.stats.banners == 2
    assert second[0].epoch == first[0].epoch + 1 and second[0].board_time_us == 2000
    assert parser.stats.seq_restarts == 0 and parser.stats.lost == 0


def test_reset_by_sequence_restart_without_banner() -> None:
    parser = StreamParser()
    parser.feed(BANNER + frames(range(200)))
    out = samples_of(parser.feed(frames(range(2, 5))))  # rebooted, banner and 2 frames lost
    assert parser.stats.seq_restarts == 1 and parser.stats.resets == 1
    assert out[0].lost_before == 2 and out[0].board_time_us == 6000
    # a forward sequence number whose board time went backwards is a restart too
    parser2 = StreamParser()
    parser2.feed(BANNER + frames(range(3)))
    parser2.feed(p.encode_sample(p.SampleFrame(10, 1000, (0, 0, 0))))
    assert parser2.stats.seq_restarts == 1


def test_sequence_and_timestamp_wrap() -> None:
    parser = StreamParser()
    ks = list(range(65530, 65542))
    start = p.SampleFrame(65530 & 0xFFFF, 0xFFFFF000, (0, 0, 0))
    stream = INFO + p.encode_sample(start)
    for i, k in enumerate(ks[1:], start=1):
        stream += p.encode_sample(
            p.SampleFrame(k & 0xFFFF, (0xFFFFF000 + i * 2000) & 0xFFFFFFFF, (1, 2, 3))
        )
    out = samples_of(parser.feed(stream))
    assert [s.seq for s in out][-3:] == [3, 4, 5]
    assert [s.board_time_us - out[0].board_time_us for s in out] == [2000 * i for i in range(12)]
    assert parser.stats.resets == 0 and parser.stats.lost == 0


def test_unknown_type_with_valid_crc_is_skipped() -> None:
    parser = StreamParser(require_handshake=False)
    out = parser.feed(p.encode_frame(0x42, b"future") + frames([0]))
    assert isinstance(out[0], p.UnknownFrame) and parser.stats.unknown_types == 1
    assert len(samples_of(out)) == 1


def test_bad_length_rejected_immediately() -> None:
    parser = StreamParser(require_handshake=False)
    out = parser.feed(b"\xa5\x5a\x01\x30" + frames([0]))  # sample type with length 48
    assert len(samples_of(out)) == 1 and parser.stats.length_errors == 1
    check_invariant(parser)


def test_buffer_stays_bounded() -> None:
    decoder = FrameDecoder(ParserStats())
    rng = np.random.default_rng(3)
    for _ in range(200):
        noise = rng.integers(0, 256, 500, dtype=np.uint8).tobytes()
        decoder.feed(noise.replace(b"\x5a", b"\xa5") + b"\xa5\x5a\x10\x20")
        assert decoder.buffered <= p.OVERHEAD + p.MAX_PAYLOAD


def test_one_percent_corruption_over_1e5_frames() -> None:
    """No frame with a wrong value is ever accepted, and every lost frame is counted."""
    n = 100_000
    rng = np.random.default_rng(20240611)
    clean = frames(range(n))
    buf = np.frombuffer(clean, dtype=np.uint8).copy()
    hits = rng.random(buf.size) < 0.01
    buf[hits] ^= rng.integers(1, 256, int(hits.sum()), dtype=np.uint8)
    stream = BANNER + buf.tobytes() + p.encode_sample(sample(n))  # a clean last frame
    parser = StreamParser()
    got = []
    for start in range(0, len(stream), 4096):
        got += samples_of(parser.feed(stream[start : start + 4096]))
    stats = parser.stats
    wrong = [s for s in got if (s.seq, s.adc, s.flags) != (
        sample(s.board_time_us // 2000 - 1).seq,
        sample(s.board_time_us // 2000 - 1).adc,
        0,
    )]
    assert wrong == []
    assert [s.board_time_us for s in got] == sorted({s.board_time_us for s in got})
    assert stats.resets == stats.duplicates == stats.reordered == 0
    assert stats.samples + stats.lost == n + 1  # every frame is either delivered or counted
    hit_at = np.flatnonzero(hits)
    corrupted_frames = len(set(hit_at // p.SAMPLE_FRAME_LEN))
    sync_broken = len(set(hit_at[hit_at % p.SAMPLE_FRAME_LEN < 2] // p.SAMPLE_FRAME_LEN))
    assert stats.lost == corrupted_frames  # ~17 % of frames carry a flipped byte
    # a frame whose sync survived is rejected by its length or CRC; one without is skipped
    assert stats.crc_errors + stats.length_errors >= corrupted_frames - sync_broken
    assert stats.bytes_skipped >= corrupted_frames * p.SAMPLE_FRAME_LEN
    check_invariant(parser)


def test_corruption_with_dropped_and_inserted_bytes() -> None:
    n = 10_000
    rng = np.random.default_rng(7)
    clean = bytearray(frames(range(n)))
    ops = np.sort(rng.choice(len(clean), 300, replace=False))[::-1]
    for i, pos in enumerate(ops):
        if i % 2:
            del clean[pos]
        else:
            clean[pos:pos] = rng.integers(0, 256, 3, dtype=np.uint8).tobytes()
    parser = StreamParser()
    got = samples_of(parser.feed(BANNER + bytes(clean) + p.encode_sample(sample(n))))
    assert all(s.adc == sample(s.board_time_us // 2000 - 1).adc for s in got)
    assert parser.stats.samples + parser.stats.lost == n + 1
    check_invariant(parser)
