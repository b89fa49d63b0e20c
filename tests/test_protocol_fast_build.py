"""build_payload's struct fast path: byte-identical to construct, errors unchanged."""

from __future__ import annotations

import enum
import struct
from typing import Any

import pytest
from construct import Array, Container, Default, FormatField, ListContainer
from hypothesis import given
from hypothesis import strategies as st

from protocol.framing import Frame
from protocol.messages import (
    _FAST_PLANS,
    FAST_BUILD_COMMANDS,
    MESSAGES,
    MessageError,
    _build_with_construct,
    _fast_pack,
    build_payload,
    parse_frame,
    spec_for,
)

ALL_COMMANDS = {c for c, _ in MESSAGES}
FAST = sorted(FAST_BUILD_COMMANDS)


def _int_strategy(field: FormatField) -> st.SearchStrategy[int]:
    """Every integer the FormatField's struct code accepts (range from its size and sign)."""
    bits = 8 * struct.calcsize(field.fmtstr)
    if field.fmtstr[-1].islower():
        return st.integers(-(1 << (bits - 1)), (1 << (bits - 1)) - 1)
    return st.integers(0, (1 << bits) - 1)


def _draw_values(data: st.DataObject, command: str) -> dict[str, Any]:
    """Random valid field values of ``command``, read off its construct layout."""
    values: dict[str, Any] = {}
    for sc in spec_for(command).layout.subcons:
        inner = sc.subcon
        if isinstance(inner, Default):  # an optional field ('b' age_ms): drawn like the rest
            inner = inner.subcon
        if isinstance(inner, Array):
            items = data.draw(
                st.lists(_int_strategy(inner.subcon), min_size=inner.count, max_size=inner.count)
            )
            values[sc.name] = data.draw(
                st.sampled_from([items, tuple(items), ListContainer(items)]), label=sc.name
            )
        else:
            values[sc.name] = data.draw(_int_strategy(inner), label=sc.name)
    return values


def _construct_message(command: str, values: dict[str, Any]) -> str:
    """The MessageError text the construct path gives for ``values`` (plain dict, lists)."""
    spec = spec_for(command)
    with pytest.raises(Exception) as info:
        spec.layout.build(values)
    return f"cannot build {spec.name} ('{command}'): {info.value}"


def test_fast_build_covers_exactly_the_integer_only_layouts():
    assert sorted(FAST_BUILD_COMMANDS) == sorted("vVadDbEHwuqQstRfFiInN")
    # text labels (A, S) and the nested BlCtrlParams (W) stay with construct
    assert sorted(ALL_COMMANDS - FAST_BUILD_COMMANDS) == sorted("ASW")


def test_fast_plan_size_matches_the_construct_layout():
    for command in FAST:
        assert _FAST_PLANS[command].packer.size == spec_for(command).size, command


@given(st.data())
def test_fast_path_is_byte_identical_to_construct_for_random_valid_fields(data):
    command = data.draw(st.sampled_from(FAST), label="command")
    values = _draw_values(data, command)
    reference = spec_for(command).layout.build(values)
    assert _fast_pack(_FAST_PLANS[command], values, {}) == reference  # taken, not fallen back
    assert build_payload(command, values) == reference
    assert build_payload(command, **values) == reference
    assert build_payload(command, Container(values)) == reference


@given(st.data())
def test_keywords_override_fields_on_the_fast_path(data):
    command = data.draw(st.sampled_from([c for c in FAST if _FAST_PLANS[c].fields]))
    values = _draw_values(data, command)
    names = list(values)
    in_kw = data.draw(st.sets(st.sampled_from(names)), label="in_kw")
    # fields hold a refused value wherever a keyword takes over
    fields = {n: (-1 if n in in_kw else v) for n, v in values.items()}
    kw = {n: values[n] for n in in_kw}
    reference = spec_for(command).layout.build(values)
    assert _fast_pack(_FAST_PLANS[command], fields, kw) == reference
    assert build_payload(command, fields, **kw) == reference


@given(st.data())
def test_parsed_container_with_io_key_rebuilds_to_the_same_payload(data):
    command = data.draw(st.sampled_from(FAST))
    payload = spec_for(command).layout.build(_draw_values(data, command))
    fields = parse_frame(Frame(1, command, payload)).fields
    assert "_io" in fields
    assert _fast_pack(_FAST_PLANS[command], fields, {}) == payload
    assert build_payload(command, fields) == payload


ANALOG = [0] * 32
INVALID = [
    pytest.param("d", {"interval": 300}, id="out-of-range"),
    pytest.param("E", {"mode": 0, "requests": 0, "altitude_setpoint_mm": 40000}, id="missing"),
    pytest.param("D", {"status": [1, 2, 3], "analog": ANALOG}, id="array-too-long"),
    pytest.param("D", {"status": [1], "analog": ANALOG}, id="array-too-short"),
    pytest.param("D", {"status": [1, 2, 3], "analog": ANALOG[1:]}, id="array-lengths-trade-off"),
    pytest.param("d", {"interval": 1.0}, id="float"),
    pytest.param(
        "b",
        {
            "sequence": 0,
            "flags": 0,
            "position_mm": [0, 0.5, 0],
            "velocity_mm_s": [0] * 3,
            "attitude_cdeg": [0] * 3,
            "target_mm": [0] * 3,
            "age_ms": 0,
        },
        id="float-in-array",
    ),  # fmt: skip
    pytest.param("t", {"setpoint": 5}, id="array-not-a-sequence"),
    pytest.param("t", {"setpoint": [0, 0, 0, 0, 0, 256]}, id="array-item-out-of-range"),
    pytest.param("H", {"hold": None, "sequence": 0}, id="none"),
    pytest.param("D", {"status": [1, [2]], "analog": ANALOG}, id="nested-list"),
]


@pytest.mark.parametrize(("command", "values"), INVALID)
def test_invalid_fields_fall_back_and_raise_constructs_message(command, values):
    expected = _construct_message(command, values)
    assert _fast_pack(_FAST_PLANS[command], values, {}) is None
    with pytest.raises(MessageError) as from_fields:
        build_payload(command, values)
    assert str(from_fields.value) == expected
    with pytest.raises(MessageError) as from_kw:
        build_payload(command, **values)
    assert str(from_kw.value) == expected


class Mode(enum.IntEnum):
    RUNNING = 2


class IndexList(list):
    """A list that struct takes as the integer 1; _plain turns it into a plain list."""

    def __index__(self) -> int:
        return 1


@pytest.mark.parametrize(
    ("command", "fields", "kw"),
    [
        pytest.param("H", None, {"hold": True, "sequence": Mode.RUNNING}, id="bool-and-intenum"),
        pytest.param("t", None, {"setpoint": bytes(range(6))}, id="bytes-array"),
        pytest.param("t", None, {"setpoint": range(6)}, id="range-array"),
        pytest.param("d", [("interval", 7)], {}, id="fields-as-pairs"),
        pytest.param("d", (), {"interval": 7}, id="falsy-non-mapping-fields"),
        pytest.param("t", {"setpoint": ((1,), 0, 0, 0, 0, 0)}, {}, id="tuple-item-plained"),
        pytest.param("t", {"setpoint": [0] * 6}, {"setpoint": (1,)}, id="kw-array-too-short"),
        pytest.param("d", {"interval": IndexList()}, {}, id="field-plained-to-list"),
        pytest.param("d", None, {"interval": IndexList()}, id="keyword-not-plained"),
        pytest.param("t", {"setpoint": [IndexList()] * 6}, {}, id="field-item-plained-to-list"),
        pytest.param("t", None, {"setpoint": [IndexList()] * 6}, id="keyword-item-not-plained"),
    ],
)
def test_unusual_inputs_give_the_construct_result(command, fields, kw):
    try:  # the construct path as it was before the fast path
        expected: bytes | str = _build_with_construct(spec_for(command), fields, kw)
    except MessageError as exc:
        expected = str(exc)
    try:
        got: bytes | str = build_payload(command, fields, **kw)
    except MessageError as exc:
        got = str(exc)
    assert got == expected


def test_unknown_command_still_raises_message_error():
    with pytest.raises(MessageError, match="unknown command 'Z'"):
        build_payload("Z", interval=1)


@pytest.mark.parametrize("command", FAST)
@given(data=st.data())
def test_fast_parse_gives_what_construct_parse_gives(command: str, data: st.DataObject) -> None:
    """parse_frame's struct path: same keys in the same order (``_io`` first), same values
    and types (arrays as ListContainers), and an ``_io`` stream holding the same bytes at
    the same position as construct's own parse leaves."""
    spec = spec_for(command)
    payload = data.draw(st.binary(min_size=spec.size, max_size=spec.size))
    pad = data.draw(st.binary(max_size=(-spec.size) % 3))  # the framing's zero padding
    ours = parse_frame(Frame(1, command, payload + pad)).fields
    ref = spec.layout.parse(payload)
    assert list(ours.keys()) == list(ref.keys())
    for key in ref:
        if key == "_io":
            assert ours._io.getvalue() == ref._io.getvalue()
            assert ours._io.tell() == ref._io.tell()
        else:
            assert type(ours[key]) is type(ref[key])
            assert ours[key] == ref[key]
    assert ours == ref


def test_parse_keeps_construct_for_the_layouts_without_a_fast_plan() -> None:
    for command in sorted(ALL_COMMANDS - FAST_BUILD_COMMANDS):
        spec = spec_for(command)
        payload = bytes(range(1, spec.size + 1))
        if command in ("A", "S"):  # text fields: printable ASCII
            payload = bytes([spec.size % 26]) + b"x" * (spec.size - 1)
        assert parse_frame(Frame(1, command, payload)).fields == spec.layout.parse(payload)
