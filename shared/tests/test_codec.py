"""Codec round-trips: numpy arrays bit-exact (dtype, shape, bytes), models, nested data."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from asbuilt.core import codec
from asbuilt.core.errors import InputError
from asbuilt.core.messages import Camera, MaskSet, RenderResult

DTYPES = st.sampled_from(["u1", "i1", "<u2", "<i4", "<i8", "<f2", "<f4", "<f8", ">f4", ">i4", "?", "<c8"])


@settings(max_examples=150, deadline=None)
@given(hnp.arrays(dtype=DTYPES, shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=7)))
def test_array_round_trip_is_bit_exact(arr):
    out = codec.decode(codec.encode({"a": arr}))["a"]
    assert out.dtype == arr.dtype
    assert out.shape == arr.shape
    assert out.tobytes() == arr.tobytes(order="C")


@settings(max_examples=60, deadline=None)
@given(
    st.recursive(
        st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats(allow_nan=False) | st.text() | st.binary(),
        lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=5), children, max_size=4),
        max_leaves=12,
    )
)
def test_plain_data_round_trip(value):
    assert codec.decode(codec.encode(value)) == value


def test_non_contiguous_and_fortran_arrays():
    base = np.arange(60, dtype=np.float32).reshape(3, 4, 5)
    for arr in (base[:, ::2], np.asfortranarray(base), base.T):
        out = codec.decode(codec.encode(arr))
        np.testing.assert_array_equal(out, arr)


def _camera(w=1920, h=1080):
    return Camera(width=w, height=h, K=[[1000, 0, w / 2], [0, 1000, h / 2], [0, 0, 1]], world_to_camera=np.eye(4))


def test_full_hd_render_result_round_trip_bit_exact():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (1080, 1920, 3), dtype=np.uint8)
    depth = rng.random((1080, 1920), dtype=np.float32) * 20
    depth[0, 0] = np.nan
    alpha = rng.random((1080, 1920), dtype=np.float32)
    ids = rng.integers(-1, 10**6, (1080, 1920), dtype=np.int32)
    msg = RenderResult(camera=_camera(), rgb=rgb, depth_m=depth, alpha=alpha, max_weight_id=ids)
    back = codec.decode_model(codec.encode_model(msg), RenderResult)
    assert back.rgb.tobytes() == rgb.tobytes()
    assert back.depth_m.tobytes() == depth.tobytes()
    assert back.max_weight_id.dtype == np.int32 and back.max_weight_id.tobytes() == ids.tobytes()
    assert back.camera == msg.camera


def test_mask_set_round_trip():
    rng = np.random.default_rng(1)
    masks = rng.random((5, 37, 53)) > 0.6
    ms = MaskSet.from_dense(masks, rng.random(5))
    back = codec.decode_model(codec.encode_model(ms), MaskSet)
    np.testing.assert_array_equal(back.dense(), masks)
    assert back.packed.nbytes <= (37 * 53 * 5) // 8 + 5


def test_garbage_is_a_clear_input_error():
    with pytest.raises(InputError):
        codec.decode(b"\xc1\xc1\xc1")
    with pytest.raises(InputError, match="Camera"):
        codec.decode_model(codec.encode({"width": 3}), Camera)


def test_object_arrays_are_refused():
    with pytest.raises(InputError):
        codec.encode(np.array([object()], dtype=object))
