"""Codec of the 16-byte packets: golden bytes, round trips, the resynchronising parser."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmcli.device.falcon import codec, kinematics
from swarmcli.device.falcon.codec import (
    LED_BLUE,
    LED_GREEN,
    LED_RED,
    MOTOR_LIMIT,
    Command,
    FrameParser,
    Reply,
    decode_command,
    decode_reply,
    encode_command,
    encode_reply,
)
from swarmcli.device.falcon.motors import motor_commands

GOLDEN_COMMAND = b"<EGAAMJPPAAAADA>"
GOLDEN_REPLY = b"<MPNPMPNPMPNP\xb5A>"

motor = st.integers(-MOTOR_LIMIT, MOTOR_LIMIT)
commands = st.builds(Command, st.tuples(motor, motor, motor),
                     st.sampled_from([0, LED_GREEN, LED_BLUE, LED_RED, LED_GREEN | LED_RED,
                                      LED_GREEN | LED_BLUE | LED_RED]), st.booleans())
enc = st.integers(-0x8000, 0x7FFF)
replies = st.builds(Reply, st.tuples(enc, enc, enc), st.integers(0, 15), st.integers(0, 7),
                    st.integers(0, 0xFF - 0x41))


def test_golden_command_from_the_fact_sheet():
    cmd = Command((100, -100, 0), leds=LED_GREEN, homing=True)
    assert encode_command(cmd) == GOLDEN_COMMAND
    assert decode_command(GOLDEN_COMMAND) == cmd


def test_golden_reply_from_the_fact_sheet():
    reply = decode_reply(GOLDEN_REPLY)
    assert reply == Reply((-516, -516, -516), buttons=0x4, homed=0x7)
    assert reply.all_homed
    assert encode_reply(reply) == GOLDEN_REPLY


def test_reply_status_byte_splits_buttons_and_homed_flags():
    frame = encode_reply(Reply((1, 2, 3), buttons=0x9, homed=0x2))
    assert frame[13] == 0x41 + 0x29
    r = decode_reply(frame)
    assert (r.buttons, r.homed, r.all_homed) == (0x9, 0x2, False)


@pytest.mark.parametrize("value", [MOTOR_LIMIT + 1, -MOTOR_LIMIT - 1, 40000, -32768])
def test_commands_outside_the_limit_are_refused_not_wrapped(value):
    with pytest.raises(ValueError, match="outside"):
        Command((value, 0, 0))


@pytest.mark.parametrize("bad", [{"leds": 0x01}, {"leds": 0x10}, {"motors": (1, 2)},
                                 {"motors": (1.5, 0, 0)}])
def test_malformed_commands_are_refused(bad):
    kwargs = {"motors": (0, 0, 0), **bad}
    with pytest.raises(ValueError):
        Command(**kwargs)


@pytest.mark.parametrize("frame", [
    GOLDEN_REPLY[:15], GOLDEN_REPLY + b">", b"(" + GOLDEN_REPLY[1:], GOLDEN_REPLY[:15] + b")",
    GOLDEN_REPLY[:3] + b"Q" + GOLDEN_REPLY[4:], GOLDEN_REPLY[:3] + b"<" + GOLDEN_REPLY[4:],
])
def test_decode_rejects_malformed_frames(frame):
    with pytest.raises(ValueError):
        decode_reply(frame)


def test_decode_command_rejects_reply_only_status_values():
    with pytest.raises(ValueError):
        decode_command(GOLDEN_REPLY)  # 0xB5 is not a command's LED byte


@given(commands)
def test_command_round_trip(cmd):
    frame = encode_command(cmd)
    assert len(frame) == 16 and frame[0] == 0x3C and frame[15] == 0x3E
    assert decode_command(frame) == cmd


@given(replies)
def test_reply_round_trip(reply):
    assert decode_reply(encode_reply(reply)) == reply


@settings(max_examples=300)
@given(st.binary(max_size=400), st.lists(st.integers(1, 40), max_size=20))
def test_parser_never_raises_on_random_bytes(data, cuts):
    parser = FrameParser()
    pos = 0
    out = []
    for n in cuts + [len(data)]:
        out += parser.feed(data[pos:pos + n])
        pos += n
    assert all(isinstance(r, Reply) for r in out)
    assert parser.pending <= 15


garbage = st.binary(max_size=40)


@settings(max_examples=300)
@given(st.lists(st.tuples(garbage, replies), min_size=1, max_size=8), garbage,
       st.integers(1, 64))
def test_parser_recovers_frames_embedded_in_garbage(pieces, tail, chunk):
    stream = b"".join(g + encode_reply(r) for g, r in pieces) + tail
    parser = FrameParser()
    got = []
    for i in range(0, len(stream), chunk):
        got += parser.feed(stream[i:i + chunk])
    wanted = [r for _, r in pieces]
    # Every embedded frame comes out, in order; garbage may (rarely) hold frames of its own.
    it = iter(got)
    assert all(any(g == w for g in it) for w in wanted)
    clean = [g for g, _ in pieces] + [tail]
    if not any(b"<" in g for g in clean):
        assert got == wanted


def test_torn_packet_never_yields_bogus_buttons_or_homing():
    # PR #30 of libnifalcon: a 14-byte partial read followed by the next packet.
    good = encode_reply(Reply((10, 20, 30), buttons=0, homed=0))
    parser = FrameParser()
    assert parser.feed(good[:14]) == []
    out = parser.feed(good)  # the rest of the first packet was lost
    assert out == [Reply((10, 20, 30), buttons=0, homed=0)]
    assert parser.malformed == 1


def test_parser_counts_and_skips_corrupt_frames():
    a = encode_reply(Reply((1, 1, 1), 1, 7))
    b = encode_reply(Reply((2, 2, 2), 2, 7))
    corrupt = a[:13] + b"?" + a[14:]
    parser = FrameParser()
    assert parser.feed(b"xx" + corrupt + b + b">>") == [Reply((2, 2, 2), 2, 7)]
    assert parser.malformed == 3  # leading junk, the corrupt frame, trailing junk


def test_parser_with_command_decoder():
    parser = FrameParser(decode_command)
    assert parser.feed(GOLDEN_COMMAND + GOLDEN_COMMAND[:7]) == [decode_command(GOLDEN_COMMAND)]
    assert parser.feed(GOLDEN_COMMAND[7:]) == [decode_command(GOLDEN_COMMAND)]


inside = st.tuples(st.floats(-0.045, 0.045), st.floats(-0.045, 0.045), st.floats(0.085, 0.165))
forces = st.tuples(*[st.floats(-1e6, 1e6, allow_nan=False)] * 3)


@settings(max_examples=300)
@given(inside, forces, st.floats(1.0, 1e6))
def test_no_encoded_command_exceeds_the_limit_for_any_force(p, f, gain):
    try:
        motors = motor_commands(p, f, gain=gain)
    except kinematics.KinematicsError:
        return  # outside the reach or singular: the haptic loop sends zero force then
    assert max(abs(m) for m in motors) <= MOTOR_LIMIT
    frame = encode_command(Command(motors))
    assert decode_command(frame).motors == motors  # nothing wrapped on the way
    assert codec.FRAME_LEN == len(frame)
