import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.io.protocol import (
    DRIVE_WIRE_BYTES,
    STATUS_WIRE_BYTES,
    STOP_WIRE_BYTES,
    CrcError,
    DriveFrame,
    FrameError,
    ProtocolError,
    StatusFrame,
    StopFrame,
    StreamDecoder,
    cobs_decode,
    cobs_encode,
    crc8,
    decode,
    encode,
)

u8 = st.integers(0, 255)
cmd = st.integers(-127, 127)
drives = st.builds(DriveFrame, u8, cmd, cmd)
stops = st.builds(StopFrame, u8)
statuses = st.builds(StatusFrame, u8, u8, st.integers(0, 65535), u8, cmd, cmd, u8, u8)
frames = st.one_of(drives, stops, statuses)


def test_crc_check_value():
    assert crc8(b"123456789") == 0xF4


def test_wire_sizes():
    assert len(encode(DriveFrame(0, 0, 0))) == DRIVE_WIRE_BYTES == 7
    assert len(encode(StopFrame(0))) == STOP_WIRE_BYTES
    assert len(encode(StatusFrame(0, 0, 0, 0, 0, 0))) == STATUS_WIRE_BYTES


def test_known_drive_bytes():
    # type 'D', seq 1, left 100, right -100 (0x9c), crc 0xd4, COBS code 6, delimiter
    assert encode(DriveFrame(1, 100, -100)) == bytes.fromhex("064401649cd400")


@given(st.binary(max_size=600))
def test_cobs_round_trip(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


@given(frames)
def test_round_trip(frame):
    wire = encode(frame)
    assert wire.count(0) == 1
    assert wire[-1] == 0
    assert decode(wire) == (frame, len(wire))


def test_incomplete_is_nothing_yet():
    wire = encode(DriveFrame(5, 1, 2))
    assert decode(wire[:-1]) == (None, 0)


def test_bad_crc_rejected():
    payload = bytes((0x44, 7, 10, 10))
    wire = cobs_encode(payload + bytes((crc8(payload) ^ 0x01,))) + b"\x00"
    with pytest.raises(CrcError) as info:
        decode(wire)
    assert info.value.consumed == len(wire)


def test_out_of_range_command_refused():
    with pytest.raises(ValueError, match="int8"):
        encode(DriveFrame(0, 200, 0))


@given(frames, st.binary(max_size=40), frames)
def test_garbage_then_good_frame(first, garbage, last):
    dec = StreamDecoder()
    got = dec.feed(encode(first) + garbage + b"\x00" + encode(last))
    assert got[0] == first
    assert got[-1] == last


@given(frames, st.integers(1, 12), frames)
def test_torn_frame_then_next_frame(torn, cut, nxt):
    wire = encode(torn)
    cut = min(cut, len(wire) - 1)
    dec = StreamDecoder()
    block = wire[:cut] + encode(nxt)
    got = dec.feed(block)
    if got[-1] != nxt:
        # Lost only to a CRC-8 collision (1 in 256): the torn bytes and the next frame read
        # as one valid frame, e.g. StatusFrame(48, 244, 11514, 1, 1, 0, 0, 0) cut at 6 and
        # DriveFrame(0, 0, 0). assets/firmware/PROTOCOL.md, "Resynchronisation rule".
        assert got == [decode(block)[0]] and encode(got[0]) == block


def test_a_torn_frame_merged_into_a_valid_one_is_a_crc_collision():
    block = encode(StatusFrame(48, 244, 11514, 1, 1, 0, 0, 0))[:6] + encode(DriveFrame(0, 0, 0))
    got = StreamDecoder().feed(block)
    assert len(got) == 1 and isinstance(got[0], StatusFrame) and encode(got[0]) == block


@given(frames, st.binary(min_size=14, max_size=100).filter(lambda b: 0 not in b))
def test_long_garbage_without_delimiter(frame, garbage):
    dec = StreamDecoder()
    assert dec.feed(garbage) == []
    assert dec.pending < STATUS_WIRE_BYTES
    assert dec.feed(encode(frame)) == [frame]


@given(frames, st.lists(st.integers(1, 9), min_size=1, max_size=30))
def test_any_chunking(frame, sizes):
    wire = encode(frame) * 3
    dec = StreamDecoder()
    out = []
    i = 0
    for n in sizes * 5:
        out += dec.feed(wire[i : i + n])
        i += n
    out += dec.feed(wire[i:])
    assert out == [frame] * 3


def _valid(frame):
    # re-encoding gives a payload whose CRC matches: the frame came from a CRC-valid block
    payload = cobs_decode(encode(frame)[:-1])
    return crc8(payload[:-1]) == payload[-1]


@settings(max_examples=400)
@given(st.binary(max_size=300))
def test_fuzz_decode_raises_only_its_errors(data):
    try:
        frame, consumed = decode(data)
    except ProtocolError as exc:
        assert 0 < exc.consumed <= len(data)  # noqa: PT017
        return
    assert 0 <= consumed <= len(data)
    if frame is not None:
        assert _valid(frame)
        block = data[: consumed - 1]
        # the frame is the whole block or one of its tails, and that block has a good CRC
        assert block.endswith(encode(frame)[:-1])


@settings(max_examples=400)
@given(st.lists(st.one_of(st.binary(max_size=20), frames.map(encode)), max_size=20))
def test_fuzz_stream(chunks):
    dec = StreamDecoder()
    stream = b"".join(chunks)
    got = []
    for i in range(0, len(stream), 5):
        got += dec.feed(stream[i : i + 5])
    for frame in got:
        assert encode(frame)[:-1] in stream
    assert dec.pending <= max(STATUS_WIRE_BYTES, len(stream))


def test_frame_error_types():
    with pytest.raises(FrameError):
        decode(b"\x05\x01\x00")  # COBS code runs past the end
    with pytest.raises(FrameError):
        decode(cobs_encode(b"\x99\x00") + b"\x00")  # unknown type
