"""Every packet round-trips through its frame; a malformed frame is refused, never guessed."""

from __future__ import annotations

import struct

import pytest

from proto.bridge import (
    HEADER,
    HEARTBEAT,
    JOINT_ADDRESSES,
    PAUSED,
    RESUME,
    RESUMED,
    CmdPacket,
    ControlPacket,
    DonePacket,
    HelloPacket,
    JointsPacket,
    MacroPacket,
    Packet,
    PacketError,
    decode_packet,
    describe_packet,
    encode_packet,
)

PACKETS: list[Packet] = [
    MacroPacket(1, "goForward", "empty", "a", 0),
    MacroPacket(2**32 - 1, "climbUpFlatStairTall", "carrying", "b", -2),
    JointsPacket(3, (0.5, -1.0, 0.25, 2.0, -0.125), 9.0),
    JointsPacket(4, (0.0,) * 5, 0.5, JOINT_ADDRESSES[2]),
    CmdPacket(5, "pause"),
    CmdPacket(6, "ünïcode"),
    ControlPacket(RESUME),
    ControlPacket(HEARTBEAT),
    ControlPacket(PAUSED, 7),
    ControlPacket(RESUMED, 7),
    HelloPacket(41, "cdcdcdcdcdcdcdcd"),
    HelloPacket(0),
    DonePacket(8),
    DonePacket(9, "unknown_macro"),
]


@pytest.mark.parametrize("packet", PACKETS, ids=describe_packet)
def test_round_trip(packet: Packet) -> None:
    frame = encode_packet(packet)
    assert decode_packet(frame) == packet
    _command, address, _seq, n = HEADER.unpack_from(frame)
    assert n == len(frame) - HEADER.size and address == packet.address


def test_joints_carry_float32_radians() -> None:
    frame = encode_packet(JointsPacket(3, (0.1, 0.2, 0.3, 0.4, 0.5), 9.0))
    assert len(frame) == HEADER.size + 6 * 4
    back = decode_packet(frame)
    assert isinstance(back, JointsPacket)
    assert back.joint_angles_rad == pytest.approx((0.1, 0.2, 0.3, 0.4, 0.5), abs=1e-7)


@pytest.mark.parametrize(
    ("frame", "reason"),
    [
        (b"", "shorter than the header"),
        ("text", "text frame"),
        (HEADER.pack(0x10, 0, 1, 5) + b"\x00\x00", "body bytes"),
        (HEADER.pack(0x7F, 0, 1, 0), "unknown command"),
        (HEADER.pack(0x11, 0x55, 1, 24) + b"\x00" * 24, "I2C address"),
        (HEADER.pack(0x11, 0, 1, 4) + b"\x00" * 4, "JOINTS body"),
        (HEADER.pack(0x10, 0, 1, 3) + b"\x00\x00\x00", "action id"),
        (HEADER.pack(0x10, 0, 1, 4) + b"\x05\x00\x00g", "out of range"),
        (HEADER.pack(0x12, 0, 1, 2) + b"\xff\xfe", "UTF-8"),
        (HEADER.pack(0x13, 0, 0, 1) + b"\x00", "no body"),
        (HEADER.pack(0x21, 0, 1, 1) + b"\x09", "status"),
        (HEADER.pack(0x20, 0, 0, 2) + b"\x00\x00", "HELLO"),
    ],
)
def test_malformed_frames_are_refused(frame: bytes | str, reason: str) -> None:
    with pytest.raises(PacketError, match=reason):
        decode_packet(frame)


def test_a_control_packet_must_be_control() -> None:
    with pytest.raises(PacketError):
        encode_packet(ControlPacket(0x10))
    with pytest.raises(struct.error):
        encode_packet(MacroPacket(-1, "goForward", "empty", "a", 0))
