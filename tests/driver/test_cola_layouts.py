"""Every layout of the registry round-trips random values through both dialects."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from driver.cola import (
    LAYOUTS,
    REQUEST_KINDS,
    ColaConnection,
    DeviceTime,
    Dialect,
    Role,
    Telegram,
    encode_telegram,
)
from driver.cola.layouts import (
    FIELD_CONFIG,
    Choice,
    Field,
    Float32,
    Int,
    Layout,
    Opt,
    OutputStates,
    Repeat,
    Str,
    Time,
    layout_for,
)
from driver.cola.scandata import ScanField

TEXT = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=12)


def concat(parts) -> list:
    return [v for part in parts for v in part]


def flat(field: Field) -> st.SearchStrategy[list]:
    """Values a field contributes to the flat argument tuple (a list, in order)."""
    if isinstance(field, Int):
        lo = -(1 << (field.bits - 1)) if field.signed else 0
        hi = (1 << (field.bits - 1)) - 1 if field.signed else (1 << field.bits) - 1
        return st.integers(lo, hi).map(lambda v: [v])
    if isinstance(field, Float32):
        return st.floats(width=32, allow_nan=False).map(lambda v: [v])
    if isinstance(field, Str):
        return TEXT.map(lambda v: [v])
    if isinstance(field, Time):
        u8 = st.integers(0, 255)
        return st.builds(DeviceTime, st.integers(0, 65535), u8, u8, u8, u8, u8,
                         st.integers(0, 2**32 - 1)).map(lambda v: [v])  # fmt: skip
    if isinstance(field, OutputStates):
        pair = st.tuples(st.integers(0, 255), st.integers(0, 2**32 - 1))
        return st.lists(pair, max_size=12).map(lambda v: [tuple(v)])
    if isinstance(field, Repeat):
        items = seq(field.items)
        limit = 3 if field.max_count is None else min(3, field.max_count)
        return st.lists(items, max_size=limit).map(lambda rows: [len(rows), *concat(rows)])
    if isinstance(field, Opt):
        inner = seq(field.items)
        block = inner.map(lambda vals: vals[0] if field.single else tuple(vals))
        return st.one_of(st.none(), block).map(lambda v: [v])
    raise TypeError(field)


def seq(fields) -> st.SearchStrategy[list]:
    if not fields:
        return st.just([])
    return st.tuples(*(flat(f) for f in fields)).map(concat)


def args_for(layout: Layout) -> st.SearchStrategy[tuple]:
    if isinstance(layout, Choice):
        return st.one_of(*(args_for(alt) for alt in layout.alternatives))
    return seq(layout.fields).map(tuple)


CASES = sorted(
    (k, lay) for k, lay in LAYOUTS.items() if not any(isinstance(f, ScanField) for f in lay.fields)
)
CASES.append((("sRA", "field007"), FIELD_CONFIG))


def roundtrip(tel: Telegram, dialect: Dialect) -> Telegram:
    frame = encode_telegram(tel, dialect)
    role = Role.DEVICE if tel.kind in REQUEST_KINDS else Role.CLIENT
    conn = ColaConnection(role)
    conn.receive_data(frame)
    (got,) = list(conn.events())
    assert isinstance(got, Telegram), got
    assert encode_telegram(got, dialect) == frame
    return got


@pytest.mark.parametrize(("key", "layout"), CASES, ids=[f"{k} {n}" for (k, n), _ in CASES])
@settings(max_examples=8, deadline=None)
@given(data=st.data())
def test_layout_round_trips_both_dialects(key, layout, data):
    kind, name = key
    assert layout_for(kind, name)[0] is layout
    args = data.draw(args_for(layout))
    tel = Telegram(kind, name, args)
    from_b = roundtrip(tel, Dialect.B)
    from_a = roundtrip(tel, Dialect.A)
    assert from_b.args == args == from_a.args
