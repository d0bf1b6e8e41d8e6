"""Serialized (CDR) forms of the suite's messages, written and read without rclpy.

Why: converting a Python message to its C form is about half of an rclpy ``publish`` and most
of a ``take`` (measured here: a Vector3Stamped publish 9-40 us as a message, 3-12 us as bytes).
The control loop and the tools therefore publish and take serialized bytes, packed and unpacked
with precompiled :class:`struct.Struct` layouts. The bytes are plain XCDR1 little-endian with an
encapsulation header, exactly what rclpy's own serializer accepts (tested both ways), with zero
padding (rclpy leaves stale memory in padding).

Readers accept either byte order and any frame_id, names and array lengths, as another writer
may send them; they raise ``ValueError`` for truncated data.
"""

from __future__ import annotations

import struct
from typing import Any

__all__ = ['END_OF_RUN', 'encode_end_of_run', 'encode_encoder', 'decode_encoder', 'encode_vector3',
           'decode_vector3', 'encode_wrench', 'decode_wrench', 'decode_wrench_force',
           'encode_clock', 'decode_clock',
           'decode_header', 'Vector3Writer', 'WrenchWriter', 'EncoderWriter', 'JointStateWriter',
           'decode_joint_state', 'OdometryWriter', 'decode_odometry', 'AccelWriter']

_LE_HEADER = b'\x00\x01\x00\x00'        # CDR_LE encapsulation, options 0
_BODY = 4                                # body offsets are counted after the encapsulation


def _align(offset: int, n: int) -> int:
    return offset + (-(offset - _BODY)) % n


def _endian(data: bytes | memoryview) -> str:
    if len(data) < 12:
        raise ValueError(f'CDR message of {len(data)} bytes is truncated')
    return '<' if data[1] & 1 else '>'


def _string(data: bytes | memoryview, off: int, e: str) -> tuple[str, int]:
    off = _align(off, 4)
    (n,) = struct.unpack_from(e + 'I', data, off)
    off += 4
    if n == 0:
        return '', off
    end = off + n
    if end > len(data):
        raise ValueError('CDR string runs past the end of the message')
    return bytes(data[off:end - 1]).decode('utf-8', 'replace'), end


def decode_header(data: bytes | memoryview) -> tuple[int, str, int, str]:
    """(stamp ns, frame_id, offset after the header, byte order) of a stamped message."""
    e = _endian(data)
    sec, nsec = struct.unpack_from(e + 'iI', data, _BODY)
    frame, off = _string(data, _BODY + 8, e)
    return sec * 1_000_000_000 + nsec, frame, off, e


def _doubles(data: bytes | memoryview, off: int, e: str) -> tuple[tuple[float, ...], int]:
    off = _align(off, 4)
    (n,) = struct.unpack_from(e + 'I', data, off)
    off += 4
    if n == 0:
        return (), off
    off = _align(off, 8)
    if off + 8 * n > len(data):
        raise ValueError('CDR float64 sequence runs past the end of the message')
    return struct.unpack_from(f'{e}{n}d', data, off), off + 8 * n


class _Layout:
    """A fixed message layout (constant strings baked in) packed by one Struct call."""

    def __init__(self) -> None:
        self._fmt = ['<4s']
        self._off = _BODY
        self._args: list[Any] = [_LE_HEADER]
        self._vars: list[int] = []

    def _pad(self, n: int) -> None:
        pad = (-(self._off - _BODY)) % n
        if pad:
            self._fmt.append(f'{pad}x')
            self._off += pad

    def var(self, code: str, size: int) -> '_Layout':
        self._pad(size)
        self._fmt.append(code)
        self._vars.append(len(self._args))
        self._args.append(None)
        self._off += size
        return self

    def const(self, code: str, size: int, value: Any) -> '_Layout':
        self._pad(size)
        self._fmt.append(code)
        self._args.append(value)
        self._off += size
        return self

    def string(self, text: str) -> '_Layout':
        raw = text.encode() + b'\0'
        self.const('I', 4, len(raw))
        self._fmt.append(f'{len(raw)}s')
        self._args.append(raw)
        self._off += len(raw)
        return self

    def zeros(self, n: int) -> '_Layout':
        """``n`` float64 that are always 0 (a covariance nobody fills)."""
        self._pad(8)
        self._fmt.append(f'{8 * n}x')
        self._off += 8 * n
        return self

    def build(self) -> tuple[struct.Struct, list[Any], list[int]]:
        self._pad(4)                 # as Fast DDS sends it: the body ends 4-aligned
        return struct.Struct(''.join(self._fmt)), self._args, self._vars


class _Writer:
    def __init__(self, layout: _Layout) -> None:
        self._struct, self._template, self._vars = layout.build()

    def _pack(self, *values: Any) -> bytes:
        args = list(self._template)
        for i, v in zip(self._vars, values):
            args[i] = v
        return self._struct.pack(*args)


def _stamped(frame_id: str) -> _Layout:
    return _Layout().var('i', 4).var('I', 4).string(frame_id)


class EncoderWriter(_Writer):
    """sensor_msgs/JointState with one joint: position and velocity, no effort."""

    def __init__(self, source: str, joint: str = 'ewb_motor') -> None:
        lay = _stamped(source).const('I', 4, 1).string(joint)
        lay.const('I', 4, 1).var('d', 8).const('I', 4, 1).var('d', 8).const('I', 4, 0)
        super().__init__(lay)

    def __call__(self, t_ns: int, motor_angle_rad: float, motor_rate_rad_s: float) -> bytes:
        return self._pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000,
                          float(motor_angle_rad), float(motor_rate_rad_s))


class Vector3Writer(_Writer):
    """geometry_msgs/Vector3Stamped."""

    def __init__(self, source: str = '') -> None:
        super().__init__(_stamped(source).var('d', 8).var('d', 8).var('d', 8))

    def __call__(self, t_ns: int, x: float, y: float = 0.0, z: float = 0.0) -> bytes:
        return self._pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000,
                          float(x), float(y), float(z))


class WrenchWriter(_Writer):
    """geometry_msgs/WrenchStamped with force.z (normal) and force.x (tangential) set."""

    def __init__(self, source: str = 'ewb_pad') -> None:
        lay = _stamped(source)
        for _ in range(6):
            lay.var('d', 8)
        super().__init__(lay)

    def __call__(self, t_ns: int, normal_N: float, tangential_N: float = 0.0,
                 lateral_N: float = 0.0) -> bytes:
        return self._pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000,
                          float(tangential_N), float(lateral_N), float(normal_N), 0.0, 0.0, 0.0)


class JointStateWriter(_Writer):
    """sensor_msgs/JointState of fixed joints; each of position, velocity, effort either one
    value per joint or empty. Called with the stamp and the values of the non-empty fields in
    that order, joint by joint."""

    def __init__(self, source: str, joints: tuple[str, ...], position: bool = False,
                 velocity: bool = False, effort: bool = False) -> None:
        lay = _stamped(source).const('I', 4, len(joints))
        for joint in joints:
            lay.string(joint)
        for present in (position, velocity, effort):
            lay.const('I', 4, len(joints) if present else 0)
            if present:
                for _ in joints:
                    lay.var('d', 8)
        super().__init__(lay)

    def __call__(self, t_ns: int, *values: float) -> bytes:
        return self._pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000, *values)


class OdometryWriter(_Writer):
    """nav_msgs/Odometry of straight-line motion: position x along the road, linear velocity
    x, the orientation the identity, the covariances zero."""

    def __init__(self, frame: str = 'odom', child: str = 'base_link') -> None:
        lay = _stamped(frame).string(child)
        lay.var('d', 8).const('d', 8, 0.0).const('d', 8, 0.0)            # position
        for value in (0.0, 0.0, 0.0, 1.0):                                # orientation
            lay.const('d', 8, value)
        lay.zeros(36)
        lay.var('d', 8).const('d', 8, 0.0).const('d', 8, 0.0)            # linear
        lay.zeros(3).zeros(36)                                            # angular, covariance
        super().__init__(lay)

    def __call__(self, t_ns: int, x_m: float, vx_m_s: float) -> bytes:
        return self._pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000, float(x_m),
                          float(vx_m_s))


class AccelWriter(_Writer):
    """geometry_msgs/AccelStamped with linear x set (the angular part zero)."""

    def __init__(self, source: str = '') -> None:
        super().__init__(_stamped(source).var('d', 8).const('d', 8, 0.0).const('d', 8, 0.0)
                         .zeros(3))

    def __call__(self, t_ns: int, ax_m_s2: float) -> bytes:
        return self._pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000, float(ax_m_s2))


_CLOCK = struct.Struct('<4siI')

#: Joint name of the encoder stream's end-of-run marker: a JointState with this one name and no
#: position or velocity, sent by a plant that finished its run or is stopping. After it, silence
#: is the end of a run, not a fault.
END_OF_RUN = 'ewb_end_of_run'


def encode_end_of_run(t_ns: int, source: str) -> bytes:
    lay = _stamped(source).const('I', 4, 1).string(END_OF_RUN)
    lay.const('I', 4, 0).const('I', 4, 0).const('I', 4, 0)
    return _Writer(lay)._pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def encode_encoder(t_ns: int, motor_angle_rad: float, motor_rate_rad_s: float,
                   source: str = '') -> bytes:
    return EncoderWriter(source)(t_ns, motor_angle_rad, motor_rate_rad_s)


def encode_vector3(t_ns: int, x: float, y: float = 0.0, z: float = 0.0,
                   source: str = '') -> bytes:
    return Vector3Writer(source)(t_ns, x, y, z)


def encode_wrench(t_ns: int, normal_N: float, tangential_N: float = 0.0,
                  source: str = 'ewb_pad') -> bytes:
    return WrenchWriter(source)(t_ns, normal_N, tangential_N)


def encode_clock(t_ns: int) -> bytes:
    return _CLOCK.pack(_LE_HEADER, t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def decode_encoder(data: bytes | memoryview) -> tuple[int, str, tuple[str, ...],
                                                       tuple[float, ...], tuple[float, ...]]:
    """(stamp ns, frame_id, names, position, velocity) of a serialized sensor_msgs/JointState."""
    t_ns, frame, off, e = decode_header(data)
    off = _align(off, 4)
    (n_names,) = struct.unpack_from(e + 'I', data, off)
    off += 4
    if n_names > len(data):
        raise ValueError('CDR name sequence is longer than the message')
    names = []
    for _ in range(n_names):
        name, off = _string(data, off, e)
        names.append(name)
    position, off = _doubles(data, off, e)
    velocity, off = _doubles(data, off, e)
    return t_ns, frame, tuple(names), position, velocity


def decode_joint_state(data: bytes | memoryview
                       ) -> tuple[int, str, tuple[str, ...], tuple[float, ...],
                                  tuple[float, ...], tuple[float, ...]]:
    """(stamp ns, frame_id, names, position, velocity, effort) of a sensor_msgs/JointState."""
    t_ns, frame, names, position, velocity = decode_encoder(data)
    _, _, off, e = decode_header(data)
    off = _align(off, 4)
    (n_names,) = struct.unpack_from(e + 'I', data, off)
    off += 4
    for _ in range(n_names):
        _, off = _string(data, off, e)
    for _ in range(2):
        _, off = _doubles(data, off, e)
    effort, _ = _doubles(data, off, e)
    return t_ns, frame, names, position, velocity, effort


def decode_odometry(data: bytes | memoryview) -> tuple[int, str, float, float]:
    """(stamp ns, frame_id, pose position x, twist linear x) of a nav_msgs/Odometry."""
    t_ns, frame, off, e = decode_header(data)
    _, off = _string(data, off, e)
    off = _align(off, 8)
    (x,) = struct.unpack_from(e + 'd', data, off)
    off += 8 * (3 + 4 + 36)
    if off + 8 > len(data):
        raise ValueError('CDR Odometry is truncated')
    (vx,) = struct.unpack_from(e + 'd', data, off)
    return t_ns, frame, x, vx


def decode_vector3(data: bytes | memoryview) -> tuple[int, str, float, float, float]:
    """(stamp ns, frame_id, x, y, z) of a serialized geometry_msgs/Vector3Stamped."""
    t_ns, frame, off, e = decode_header(data)
    off = _align(off, 8)
    if off + 24 > len(data):
        raise ValueError('CDR Vector3Stamped is truncated')
    x, y, z = struct.unpack_from(e + '3d', data, off)
    return t_ns, frame, x, y, z


def decode_wrench(data: bytes | memoryview) -> tuple[int, str, float, float]:
    """(stamp ns, frame_id, force.z, force.x) of a serialized geometry_msgs/WrenchStamped."""
    t_ns, frame, off, e = decode_header(data)
    off = _align(off, 8)
    if off + 48 > len(data):
        raise ValueError('CDR WrenchStamped is truncated')
    fx, _, fz = struct.unpack_from(e + '3d', data, off)
    return t_ns, frame, fz, fx


def decode_wrench_force(data: bytes | memoryview) -> tuple[int, str, float, float, float]:
    """(stamp ns, frame_id, force.x, force.y, force.z) of a serialized WrenchStamped."""
    t_ns, frame, off, e = decode_header(data)
    off = _align(off, 8)
    if off + 48 > len(data):
        raise ValueError('CDR WrenchStamped is truncated')
    fx, fy, fz = struct.unpack_from(e + '3d', data, off)
    return t_ns, frame, fx, fy, fz


def decode_clock(data: bytes | memoryview) -> int:
    """Time in ns of a serialized rosgraph_msgs/Clock."""
    if len(data) < 12:
        raise ValueError(f'CDR Clock of {len(data)} bytes is truncated')
    e = _endian(data)
    sec, nsec = struct.unpack_from(e + 'iI', data, _BODY)
    return int(sec) * 1_000_000_000 + int(nsec)
