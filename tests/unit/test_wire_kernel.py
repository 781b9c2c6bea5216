"""The compiled codec (swarm/_wire_kernel.c) against the Python one, its judge.

What the kernel accepts, the Python decoder must accept too, to the same message bit for bit;
what our encoder writes, the kernel must accept (or it saves nothing). Everything else it
declines (None), and `decode` then gives the Python decoder's answer, DecodeError included.
The kernel's encoder writes the Python encoder's bytes, or declines.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm import messages
from swarm.messages import (
    SCHEMA_VERSION,
    CmdMsg,
    DecodeError,
    PoseMsg,
    SensorsMsg,
    decode,
    decode_python,
    encode,
    encode_python,
)
from tests.unit.test_messages import EXAMPLES, as_map, cmds, junk, mutate, poses, sensors

KERNEL = messages._KERNEL
pytestmark = pytest.mark.skipif(KERNEL is None, reason="swarm._wire_kernel not built here")

WHICH = {PoseMsg: 0, CmdMsg: 1, SensorsMsg: 2}
VALID = {PoseMsg: poses, CmdMsg: cmds, SensorsMsg: sensors}
CLASSES = list(WHICH)
FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def fields_bits(msg: Any) -> dict[str, Any]:
    """Each field with its type and exact bits (-0.0 is not 0.0; an array by its bytes)."""
    out = {}
    for name, v in vars(msg).items():
        if isinstance(v, np.ndarray):
            out[name] = ("ndarray", v.dtype.str, v.shape, v.tobytes(), v.flags.writeable)
        elif isinstance(v, float):
            out[name] = ("float", struct.pack("<d", v))
        else:
            out[name] = (type(v).__name__, v)
    return out


def judge(cls: type, data: bytes) -> tuple[Any, Any]:
    """(the kernel's answer, the Python decoder's: a message or the DecodeError)."""
    fast = KERNEL.decode(WHICH[cls], data)
    try:
        slow: Any = decode_python(cls, data)
    except DecodeError as err:
        slow = err
    return fast, slow


def assert_sound(cls: type, data: bytes) -> Any:
    """The kernel declined, or agrees with the Python decoder field by field, bit by bit."""
    fast, slow = judge(cls, data)
    if fast is not None:
        assert not isinstance(slow, DecodeError), f"the kernel took what Python rejects: {slow}"
        assert type(fast) is cls
        assert fields_bits(fast) == fields_bits(slow)
    return fast


# -- a msgpack writer that picks any valid encoding of each value -----------------------------


def _int(draw: st.DrawFn, v: int) -> bytes:
    choices = []
    if 0 <= v <= 0x7F:
        choices.append(bytes([v]))
    if -32 <= v < 0:
        choices.append(struct.pack(">b", v))
    for fmt, code in ((">B", 0xCC), (">H", 0xCD), (">I", 0xCE), (">Q", 0xCF)):
        lim = 2 ** (8 * struct.calcsize(fmt))
        if 0 <= v < lim:
            choices.append(bytes([code]) + struct.pack(fmt, v))
    for fmt, code in ((">b", 0xD0), (">h", 0xD1), (">i", 0xD2), (">q", 0xD3)):
        lim = 2 ** (8 * struct.calcsize(fmt) - 1)
        if -lim <= v < lim:
            choices.append(bytes([code]) + struct.pack(fmt, v))
    return draw(st.sampled_from(choices))


def _float(draw: st.DrawFn, v: float) -> bytes:
    choices = [b"\xcb" + struct.pack(">d", v)]
    fits = math.isfinite(v) and abs(v) <= 3.4028234663852886e38  # float32's largest
    if fits and struct.unpack(">f", struct.pack(">f", v))[0] == v:
        choices.append(b"\xca" + struct.pack(">f", v))  # exact in float32
    return draw(st.sampled_from(choices))


def _sized(draw: st.DrawFn, payload: bytes, fix: tuple[int, int] | None, codes: bytes) -> bytes:
    n = len(payload)
    choices = []
    if fix is not None and n <= fix[1]:
        choices.append(bytes([fix[0] | n]))
    for code, fmt in zip(codes, (">B", ">H", ">I"), strict=True):
        if n < 2 ** (8 * struct.calcsize(fmt)):
            choices.append(bytes([code]) + struct.pack(fmt, n))
    return draw(st.sampled_from(choices)) + payload


def pack_any(draw: st.DrawFn, v: Any, fixstr_keys: bool = False) -> bytes:
    """msgpack of `v`, each value in an encoding drawn from all that hold it; a map's keys
    as fixstr if `fixstr_keys` (what our encoder writes), else in any str encoding."""
    if v is None:
        return b"\xc0"
    if isinstance(v, bool):
        return b"\xc3" if v else b"\xc2"
    if isinstance(v, int):
        return _int(draw, v)
    if isinstance(v, float):
        return _float(draw, v)
    if isinstance(v, str):
        return _sized(draw, v.encode(), (0xA0, 31), b"\xd9\xda\xdb")
    if isinstance(v, bytes):
        return _sized(draw, v, None, b"\xc4\xc5\xc6")
    if isinstance(v, list):
        head = bytes([0x90 | len(v)]) if len(v) < 16 else b"\xdc" + struct.pack(">H", len(v))
        return head + b"".join(pack_any(draw, x) for x in v)
    if isinstance(v, dict):
        items = draw(st.permutations(list(v.items())))
        n = len(items)
        heads = ([bytes([0x80 | n])] if n < 16 else []) + [b"\xde" + struct.pack(">H", n)]
        body = b""
        for k, x in items:
            fix = fixstr_keys and isinstance(k, str) and len(k.encode()) < 32
            key = bytes([0xA0 | len(k.encode())]) + k.encode() if fix else pack_any(draw, k)
            body += key + pack_any(draw, x)
        return draw(st.sampled_from(heads)) + body
    raise TypeError(type(v))


# -- properties ------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_what_our_encoder_writes_the_kernel_takes_to_the_same_message(cls, data) -> None:
    raw = encode(data.draw(VALID[cls]))
    fast = assert_sound(cls, raw)
    assert fast is not None, "the kernel declined our own encoding"
    assert decode(cls, raw) == fast


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_any_encoding_of_a_valid_message_is_taken_or_left_to_python(cls, data) -> None:
    """Other int widths, float32, map16, str8 and bin16/32, any key order: taken where the
    keys are fixstr (ours always are), to the message Python decodes; else left to it."""
    m = as_map(data.draw(VALID[cls]))
    fixstr_keys = data.draw(st.booleans())
    raw = pack_any(data.draw, m, fixstr_keys)
    fast = assert_sound(cls, raw)
    if fixstr_keys:
        assert fast is not None, "declined a valid message with fixstr keys"


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_corrupted_messages_are_declined_or_decoded_as_python_does(cls, data) -> None:
    m = as_map(data.draw(VALID[cls]))
    for _ in range(data.draw(st.integers(1, 3))):
        m = mutate(data.draw, m)
    assert_sound(cls, msgpack.packb(m))
    assert_sound(cls, pack_any(data.draw, m))


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_typed_maps_of_junk_are_declined_or_decoded_as_python_does(cls, data) -> None:
    keys = st.sampled_from(sorted(as_map(EXAMPLES[cls])))
    m = data.draw(st.dictionaries(keys, junk, max_size=14))
    m = {**m, "v": SCHEMA_VERSION, "type": as_map(EXAMPLES[cls])["type"]}
    assert_sound(cls, msgpack.packb(m))


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data(), cut=st.integers(0, 10_000), tail=st.binary(max_size=4))
def test_truncated_or_trailing_bytes_are_declined(cls, data, cut, tail) -> None:
    raw = encode(data.draw(VALID[cls]))
    short = raw[: cut % len(raw)]
    assert assert_sound(cls, short) is None
    if tail:
        assert assert_sound(cls, raw + tail) is None


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(raw=st.binary(max_size=200))
def test_random_bytes_are_declined_or_decoded_as_python_does(cls, raw) -> None:
    assert_sound(cls, raw)


# -- what it leaves to Python -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("cls", "change"),
    [
        (PoseMsg, lambda m: m.update(x=3)),  # an int for a real: Python takes it as 3.0
        (PoseMsg, lambda m: m.update(extra=1)),  # an unknown key: Python ignores it
        (CmdMsg, lambda m: m.update(w_left=-1)),
        (SensorsMsg, lambda m: m.update(t=0)),
    ],
)
def test_valid_but_unusual_payloads_are_left_to_python(cls, change) -> None:
    m = as_map(EXAMPLES[cls])
    change(m)
    raw = msgpack.packb(m)
    assert KERNEL.decode(WHICH[cls], raw) is None
    assert decode(cls, raw) == decode_python(cls, raw)


@pytest.mark.parametrize(
    ("cls", "key", "value", "field"),
    [
        (PoseMsg, "nrid", 0, "PoseMsg.nrid"),
        (PoseMsg, "error", -1e-300, "PoseMsg.error"),
        (PoseMsg, "x", math.nan, "PoseMsg.x"),
        (PoseMsg, "role", "boss", "PoseMsg.role"),
        (PoseMsg, "seq", True, "PoseMsg.seq"),
        (CmdMsg, "tick", -1, "CmdMsg.tick"),
        (CmdMsg, "w_right", math.inf, "CmdMsg.w_right"),
        (SensorsMsg, "ranges", np.array([1.0, -2.0], "<f4").tobytes(), r"SensorsMsg.ranges\[1\]"),
        (SensorsMsg, "ranges", b"\x00\x00\x80", "SensorsMsg.ranges"),
        (SensorsMsg, "v", 2, "SensorsMsg.v"),
    ],
)
def test_a_bad_field_still_gets_the_python_decoders_error(cls, key, value, field) -> None:
    m = as_map(EXAMPLES[cls])
    m[key] = value
    raw = msgpack.packb(m)
    assert KERNEL.decode(WHICH[cls], raw) is None
    with pytest.raises(DecodeError, match=field):
        decode(cls, raw)


def test_a_decoded_scan_is_read_only_as_from_python() -> None:
    raw = encode(EXAMPLES[SensorsMsg])
    fast, slow = judge(SensorsMsg, raw)
    assert not fast.ranges.flags.writeable and not slow.ranges.flags.writeable
    with pytest.raises(ValueError):
        fast.ranges[0] = 1.0


def test_decoded_messages_stay_frozen() -> None:
    fast = KERNEL.decode(WHICH[PoseMsg], encode(EXAMPLES[PoseMsg]))
    with pytest.raises(AttributeError):
        fast.x = 1.0
    assert hash(fast) == hash(EXAMPLES[PoseMsg])


def test_the_kernel_refuses_wrong_arguments_loudly() -> None:
    with pytest.raises(TypeError):
        KERNEL.decode(0, bytearray(encode(EXAMPLES[PoseMsg])))
    with pytest.raises(ValueError):
        KERNEL.decode(3, encode(EXAMPLES[PoseMsg]))


# -- the encoder ------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_the_kernel_encodes_every_message_to_the_python_encoders_bytes(cls, data) -> None:
    msg = data.draw(VALID[cls])
    raw = KERNEL.encode(WHICH[cls], msg)
    assert raw is not None, "the kernel declined a message of the declared field types"
    assert raw == encode_python(msg)
    assert encode(msg) == raw


def _odd(draw: st.DrawFn, v: Any) -> Any:
    """`v` as another type the Python encoder converts (or refuses)."""
    if isinstance(v, bool):
        return v
    if isinstance(v, int):
        return draw(
            st.sampled_from(
                [np.int64(v) if -(2**63) <= v < 2**63 else v, v + 2**64, float(v) + 0.5, True]
            )
        )
    if isinstance(v, float):
        return draw(st.sampled_from([np.float64(v), int(v) if math.isfinite(v) else v]))
    if isinstance(v, np.ndarray):
        return draw(
            st.sampled_from(
                [v.astype(">f4"), v.astype(np.float64), v[::2], v.reshape(1, -1), list(v)]
            )
        )
    if isinstance(v, str):
        return draw(st.sampled_from([v + "\u00e9", "\ud800", b"leader"]))
    return v


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_fields_of_other_types_are_encoded_as_python_does_or_left_to_it(cls, data) -> None:
    """A numpy scalar, an int beyond int64, a float in an int field, a float64 or strided or
    2-D scan, a non-ASCII or unencodable role: the kernel writes Python's bytes or declines,
    and `encode` then does what the Python encoder does, exception included."""
    msg = data.draw(VALID[cls])
    names = list(vars(msg))
    for name in data.draw(st.lists(st.sampled_from(names), min_size=1, max_size=3, unique=True)):
        object.__setattr__(msg, name, _odd(data.draw, getattr(msg, name)))
    try:
        want: Any = encode_python(msg)
    except Exception as err:  # whatever Python raises, encode must raise too
        want = err
    raw = KERNEL.encode(WHICH[cls], msg)
    if isinstance(want, Exception):
        assert raw is None
        with pytest.raises(type(want)):
            encode(msg)
    else:
        assert raw is None or raw == want
        assert encode(msg) == want


def test_the_encoder_refuses_another_class_loudly() -> None:
    with pytest.raises(TypeError):
        KERNEL.encode(WHICH[PoseMsg], EXAMPLES[CmdMsg])
    with pytest.raises(TypeError):
        encode(object())
