"""Stream parser for the sensor board: resync, CRC check, sequence tracking, statistics (pure).

Fed by chunks (``feed(data) -> list``) from whatever owns the port; it never reads a clock
and never blocks.  Two layers:

- :class:`FrameDecoder` finds ``A5 5A``, checks the type/length and the CRC, and hands out
  decoded frames.  A candidate that fails is abandoned one byte later, so a real frame that
  starts inside a corrupted one is still found.  The buffer is bounded.
- :class:`SequenceTracker` classifies sample frames by their sequence number and board
  timestamp: in order, after a gap (frames lost), duplicated, late (reordered), or a restart
  of the sequence (the board reset and its banner was lost).

:class:`StreamParser` composes the two, starts trusting samples only after a banner or an
identify reply, and keeps one :class:`ParserStats` in which every lost byte and frame is
counted.  Invariant (tested): ``bytes_in == bytes_skipped + bytes_framed + buffered``.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import NamedTuple

from ..errors import ProtocolError
from .protocol import (
    CRC_LEN,
    HEADER_LEN,
    MAX_PAYLOAD,
    OVERHEAD,
    PAYLOAD_LEN,
    SYNC,
    BannerFrame,
    CommandFrame,
    Frame,
    FrameType,
    InfoFrame,
    SampleFlags,
    SampleFrame,
    UnknownFrame,
    crc16,
    decode_payload,
)

_U16 = 0x10000
_U32 = 0x1_0000_0000
_OVERRUN = int(SampleFlags.OVERRUN)


@dataclass(slots=True)
class ParserStats:
    """Counters for diagnostics; all only ever increase (except ``lost``, see below)."""

    bytes_in: int = 0
    bytes_framed: int = 0  # bytes inside frames whose CRC was valid
    bytes_skipped: int = 0  # bytes discarded while hunting for the next valid frame
    frames: int = 0  # frames with a valid CRC, any type
    crc_errors: int = 0  # complete candidates whose CRC failed
    length_errors: int = 0  # a known type with the wrong length, or a length > MAX_PAYLOAD
    unknown_types: int = 0  # valid CRC, type this host does not know: skipped
    untrusted_samples: int = 0  # valid sample frames before the first banner/info
    samples: int = 0  # sample frames handed out (in order or late)
    lost: int = 0  # frames missing by sequence gap (minus those that turned up late)
    lost_on_board: int = 0  # part of ``lost`` whose next frame carried OVERRUN
    duplicates: int = 0
    reordered: int = 0  # frames that arrived after a later one (handed out as late)
    banners: int = 0
    seq_restarts: int = 0  # resets seen only from the sequence (banner lost)
    resets: int = 0  # banners after the first one, plus seq_restarts
    overrun_flags: int = 0  # sample frames carrying OVERRUN


class ParsedSample(NamedTuple):
    """A sample frame with what the tracker found out about it."""

    seq: int
    t_us: int  # raw u32 board timestamp
    board_time_us: int  # unwrapped within the epoch
    epoch: int  # increments at every reset (banner or sequence restart)
    adc: tuple[int, int, int]
    flags: int
    lost_before: int  # frames missing between the previous in-order frame and this one
    late: bool = False  # arrived after a later frame: stale, do not feed a filter with it


ParserOutput = ParsedSample | Frame


class FrameDecoder:
    """Byte stream -> CRC-checked frames, with resync and a bounded buffer."""

    def __init__(self, stats: ParserStats | None = None, max_buffer: int = 4096) -> None:
        if max_buffer < OVERHEAD + MAX_PAYLOAD:
            raise ValueError(f"max_buffer {max_buffer} cannot hold one frame")
        self.stats = stats if stats is not None else ParserStats()
        self._buf = bytearray()
        self._max_buffer = max_buffer

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def clear(self) -> None:
        """Forget buffered bytes (counted as skipped), e.g. after reopening the port."""
        self.stats.bytes_skipped += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes | bytearray | memoryview) -> list[tuple[Frame, int]]:
        """Add ``data``; return every complete valid frame as (frame, crc) in stream order."""
        stats = self.stats
        stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[tuple[Frame, int]] = []
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # keep a trailing A5: it may be the first half of the next sync
                keep = 1 if n > pos and buf[n - 1] == SYNC[0] else 0
                stats.bytes_skipped += n - keep - pos
                pos = n - keep
                break
            stats.bytes_skipped += start - pos
            pos = start
            if n - pos < HEADER_LEN:
                break
            ftype = buf[pos + 2]
            length = buf[pos + 3]
            expected = PAYLOAD_LEN.get(ftype)
            if length > MAX_PAYLOAD or (expected is not None and length != expected):
                stats.length_errors += 1
                stats.bytes_skipped += 1
                pos += 1
                continue
            end = pos + OVERHEAD + length
            if end > n:
                break
            if crc16(memoryview(buf)[pos + 2 : end]) != 0:
                stats.crc_errors += 1
                stats.bytes_skipped += 1
                pos += 1
                continue
            payload = bytes(buf[pos + HEADER_LEN : end - CRC_LEN])
            try:
                frame = decode_payload(ftype, payload)
            except ProtocolError:  # valid CRC, impossible content (e.g. ACK status)
                stats.length_errors += 1
                stats.bytes_skipped += 1
                pos += 1
                continue
            stats.frames += 1
            stats.bytes_framed += end - pos
            out.append((frame, (buf[end - 2] << 8) | buf[end - 1]))
            pos = end
        del buf[:pos]
        if len(buf) > self._max_buffer:  # cannot happen with MAX_PAYLOAD frames; stay bounded
            excess = len(buf) - self._max_buffer
            stats.bytes_skipped += excess
            del buf[:excess]
        return out


@dataclass(slots=True)
class _Epoch:
    head_seq: int | None = None
    head_t: int = 0
    head_board_time: int = 0
    from_boot: bool = False  # began with a banner: the first frame should be seq 0
    recent: OrderedDict[int, int] = field(default_factory=OrderedDict)  # seq -> crc
    missing: OrderedDict[int, None] = field(default_factory=OrderedDict)


class SequenceTracker:
    """Classifies sample frames: in order, gap, duplicate, late, or a sequence restart.

    A frame behind the newest one is *late* if its sequence number was counted missing
    within the last ``window`` frames and its timestamp is older; a *duplicate* if the same
    sequence number arrived before with the same CRC; anything else going backwards (or a
    forward sequence number whose timestamp went backwards) is a *restart*: the board reset
    and its banner was lost.  Documented blind spot: a reset within ``window`` frames of a
    previous boot, whose banner is lost and whose first frames are byte-identical to the old
    ones, is taken for duplicates; a gap of 32768 frames or more (65 s at 500 Hz without
    reading) reads as a restart.
    """

    def __init__(self, stats: ParserStats | None = None, window: int = 64) -> None:
        self.stats = stats if stats is not None else ParserStats()
        self.window = window
        self.epoch = 0
        self._e = _Epoch()

    def new_epoch(self, *, from_boot: bool) -> None:
        """Start over: after a banner (``from_boot``) or when joining a running board."""
        self.epoch += 1
        self._e = _Epoch(from_boot=from_boot)

    def classify(self, frame: SampleFrame, crc: int) -> ParsedSample | None:
        """Return the annotated sample, or None for a duplicate."""
        e = self._e
        stats = self.stats
        if e.head_seq is None:
            lost = frame.seq if e.from_boot else 0
            return self._advance(frame, crc, lost, frame.t_us)
        diff = (frame.seq - e.head_seq) % _U16
        dt = (frame.t_us - e.head_t) % _U32
        if 0 < diff < _U16 // 2 and dt < _U32 // 2:
            return self._advance(frame, crc, diff - 1, e.head_board_time + dt)
        if diff != 0 and dt < _U32 // 2:  # seq backwards, time forwards: a restart
            return self._restart(frame, crc)
        seen = e.recent.get(frame.seq)
        if seen is not None:
            if seen == crc:
                stats.duplicates += 1
                return None
            return self._restart(frame, crc)
        if frame.seq in e.missing and diff != 0:
            del e.missing[frame.seq]
            stats.lost -= 1
            stats.reordered += 1
            stats.samples += 1
            self._remember(frame.seq, crc)
            back = (e.head_t - frame.t_us) % _U32
            return ParsedSample(
                frame.seq,
                frame.t_us,
                e.head_board_time - back,
                self.epoch,
                frame.adc,
                frame.flags,
                0,
                late=True,
            )
        return self._restart(frame, crc)

    # -- internals -------------------------------------------------------------------------------
    def _restart(self, frame: SampleFrame, crc: int) -> ParsedSample | None:
        self.stats.seq_restarts += 1
        self.stats.resets += 1
        self.new_epoch(from_boot=True)
        return self.classify(frame, crc)

    def _advance(self, frame: SampleFrame, crc: int, lost: int, board_time: int) -> ParsedSample:
        e = self._e
        stats = self.stats
        if lost:
            stats.lost += lost
            if frame.flags & _OVERRUN:
                stats.lost_on_board += lost
            first_missing = (frame.seq - lost) % _U16
            for k in range(max(0, lost - self.window), lost):  # oldest first
                e.missing[(first_missing + k) % _U16] = None
            while len(e.missing) > self.window:
                e.missing.popitem(last=False)
        if frame.flags & _OVERRUN:
            stats.overrun_flags += 1
        stats.samples += 1
        e.head_seq, e.head_t, e.head_board_time = frame.seq, frame.t_us, board_time
        self._remember(frame.seq, crc)
        return ParsedSample(
            frame.seq, frame.t_us, board_time, self.epoch, frame.adc, frame.flags, lost
        )

    def _remember(self, seq: int, crc: int) -> None:
        recent = self._e.recent
        recent[seq] = crc
        recent.move_to_end(seq)
        if len(recent) > self.window:
            recent.popitem(last=False)
        # a missing seq older than the window can no longer be told apart from a restart
        missing = self._e.missing
        head = self._e.head_seq
        while missing and head is not None:
            oldest = next(iter(missing))
            if (head - oldest) % _U16 > self.window:
                missing.popitem(last=False)
            else:
                break


class StreamParser:
    """Bytes in; frames and annotated samples out, trusting nothing before the handshake."""

    def __init__(
        self, *, require_handshake: bool = True, window: int = 64, max_buffer: int = 4096
    ) -> None:
        self.stats = ParserStats()
        self.decoder = FrameDecoder(self.stats, max_buffer=max_buffer)
        self.tracker = SequenceTracker(self.stats, window=window)
        self.require_handshake = require_handshake
        self.handshaken = not require_handshake

    def restart(self) -> None:
        """A new connection: drop buffered bytes and trust again only after a handshake."""
        self.decoder.clear()
        self.handshaken = not self.require_handshake
        if self.handshaken:
            self.tracker.new_epoch(from_boot=False)

    def feed(self, data: bytes | bytearray | memoryview) -> list[ParserOutput]:
        """Parse a chunk; samples come out as :class:`ParsedSample`, others as frames."""
        out: list[ParserOutput] = []
        stats = self.stats
        for frame, crc in self.decoder.feed(data):
            if type(frame) is SampleFrame:
                if not self.handshaken:
                    stats.untrusted_samples += 1
                    continue
                sample = self.tracker.classify(frame, crc)
                if sample is not None:
                    out.append(sample)
                continue
            if isinstance(frame, BannerFrame):
                stats.banners += 1
                if self.handshaken:  # we were already trusting this board: it rebooted
                    stats.resets += 1
                self.tracker.new_epoch(from_boot=True)
                self.handshaken = True
            elif isinstance(frame, InfoFrame) and not self.handshaken:
                self.tracker.new_epoch(from_boot=False)
                self.handshaken = True
            elif isinstance(frame, UnknownFrame | CommandFrame):
                stats.unknown_types += 1
            out.append(frame)
        return out


__all__ = [
    "FrameDecoder",
    "FrameType",
    "ParsedSample",
    "ParserOutput",
    "ParserStats",
    "SequenceTracker",
    "StreamParser",
]
