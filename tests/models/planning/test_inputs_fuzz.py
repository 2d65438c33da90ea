"""Bad-input properties (hypothesis): planner inputs, intrinsics files and checkpoint bytes either work or raise the
documented error type with a one-line message, never another exception."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import predict
from models.checkpoint import CheckpointError, read_checkpoint
from models.planning.types import PlanningError, check_inputs

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

_CORRUPT = st.sampled_from(["none", "none", "none", "nan", "inf", "negative", "millimetres", "empty", "hw1", "hw2",
                             "1d", "int", "small", "list"])


@st.composite
def _depths(draw):
    """A valid (H, W) float depth (table 0.6-0.8 m, nearer readings, some 0 / NaN) with at most one corruption."""
    h, w = draw(st.integers(8, 14)), draw(st.integers(8, 14))
    depths = [np.float32(v) for v in (0.0, np.nan, 0.55, 0.6, 0.62, 0.75)]  # float32 values: stored exactly
    d = draw(hnp.arrays(np.float32, (h, w), elements=st.sampled_from(depths)))
    d[h // 2, w // 2] = 0.6
    kind = draw(_CORRUPT)
    i, j = draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1))
    if kind in ("nan", "inf", "negative"):
        d[i, j] = {"nan": np.nan, "inf": np.inf, "negative": -0.1}[kind]
    return {"none": d, "nan": d, "inf": d, "negative": d, "millimetres": d * 1000, "empty": np.zeros_like(d),
            "hw1": d[..., None], "hw2": np.stack([d, d], -1), "1d": d.ravel(), "int": (d * 0).astype(np.uint16),
            "small": d[:4, :4], "list": d.tolist()}[kind]


@st.composite
def _intrinsics(draw):
    """A 3x3 K (focal 0.5-50 px, principal point in [-3, 15] px, optional skew) with at most one corruption."""
    K = np.array([[draw(st.floats(0.5, 50)), draw(st.sampled_from([0.0, 1.5])), draw(st.floats(-3, 15))],
                  [0.0, draw(st.floats(0.5, 50)), draw(st.floats(-3, 15))], [0.0, 0.0, 1.0]])
    kind = draw(st.sampled_from(["none", "none", "none", "nan", "focal", "row", "shape", "text", "lower"]))
    if kind == "nan":
        K[0, 0] = np.nan
    elif kind == "focal":
        K[1, 1] = -K[1, 1]
    elif kind == "row":
        K[2, 0] = 0.1
    elif kind == "lower":
        K[1, 0] = 0.2
    return {"shape": K[:2], "text": "fx"}.get(kind, K)


def _one_line(exc: BaseException) -> None:
    assert str(exc) and "\n" not in str(exc), repr(str(exc))


@FUZZ
@given(depth=_depths(), K=_intrinsics(), mask_kind=st.sampled_from(["none", "none", "ones", "zeros", "float", "other"]),
       top_k=st.one_of(st.integers(1, 4), st.integers(1, 4), st.integers(-2, 0), st.floats(0, 3), st.booleans()),
       image_size=st.one_of(st.none(), st.none(), st.tuples(st.integers(8, 14), st.integers(8, 14))))
def test_check_inputs_accepts_or_raises_planning_error(depth, K, mask_kind, top_k, image_size):
    shape = np.shape(depth)[:2] if isinstance(depth, np.ndarray) else (3, 3)
    mask = {"none": None, "ones": np.ones(shape, bool), "zeros": np.zeros(shape, bool),
            "float": np.ones(shape, np.float32), "other": np.ones((2, 2), bool)}[mask_kind]
    try:
        d, Km, m = check_inputs(depth, K, mask, top_k, image_size=image_size)
    except PlanningError as exc:
        _one_line(exc)
        event(f"refused: {str(exc).split(':')[0]}")
        return
    event("accepted")
    # accepted: the documented contract holds
    assert d.dtype == np.float32 and d.ndim == 2 and min(d.shape) >= 8 and np.all(np.isfinite(d)) and np.all(d >= 0)
    assert (d > 0).any() and Km.shape == (3, 3) and Km[0, 0] > 0 and Km[1, 1] > 0
    assert 0 <= Km[0, 2] <= d.shape[1] - 1 and 0 <= Km[1, 2] <= d.shape[0] - 1
    assert m is None or (m.shape == d.shape and m.dtype == bool and (m & (d > 0)).any())
    assert image_size is None or tuple(image_size) == d.shape


_junk = st.one_of(st.none(), st.booleans(), st.integers(-5, 700), st.floats(allow_nan=False), st.text(max_size=4),
                  st.lists(st.floats(-5, 5), max_size=4))


@st.composite
def _intrinsics_json(draw):
    """Valid ``{fx, fy, cx, cy}`` / ``{"K": 3x3}`` objects (optional width / height) with random corruptions."""
    if draw(st.booleans()):
        data = {"fx": 500.0, "fy": 500.0, "cx": 319.5, "cy": 239.5}
    else:
        data = {"K": [[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]]}
    if draw(st.booleans()):
        data.update(width=640, height=480)
    for _ in range(draw(st.integers(0, 2))):
        key = draw(st.sampled_from(["fx", "fy", "cx", "cy", "K", "width", "height", "x"]))
        if draw(st.booleans()):
            data.pop(key, None)
        else:
            data[key] = draw(_junk)
    return draw(st.sampled_from([data, data, data, [data], "text"]))


@FUZZ
@given(data=_intrinsics_json())
def test_intrinsics_json_loads_or_raises_input_file_error(tmp_path, data):
    path = tmp_path / "K.json"
    path.write_text(json.dumps(data))
    try:
        K, size = predict.load_intrinsics(str(path))
    except predict.InputFileError as exc:
        _one_line(exc)
        event("refused")
        return
    event("accepted")
    assert K.shape == (3, 3) and K.dtype == np.float64
    assert size is None or (len(size) == 2 and all(isinstance(x, int) and x >= 1 for x in size))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.one_of(st.binary(max_size=300), st.binary(min_size=4, max_size=200).map(lambda b: b"PK\x03\x04" + b),
                      st.binary(max_size=200).map(lambda b: b"\x80\x02" + b)))
def test_checkpoint_bytes_load_or_raise_checkpoint_error(tmp_path, blob):
    path = tmp_path / "c.ckpt"
    path.write_bytes(blob)
    with pytest.raises(CheckpointError) as info:
        read_checkpoint(path)
    _one_line(info.value)
