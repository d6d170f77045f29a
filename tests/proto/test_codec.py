"""Codec round trips and every malformed-payload case of the wire contract."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from proto import ProtoError
from proto import messages as m
from proto.codec import WIRE_DTYPES, decode_obj, encode_obj
from proto.schema import decode, encode


def _header(fid: int = 7) -> m.Header:
    return m.Header(source="test", frame_id=fid, stamp_ns=123)


def _camera(w: int = 64, h: int = 32) -> m.CameraModel:
    return m.CameraModel(fx=100.0, fy=100.0, u0=w / 2, v0=h / 2, baseline_m=0.22, height_m=1.2, pitch_rad=0.05,
                         width=w, height=h)


def _stereo(w: int = 64, h: int = 32) -> m.StereoFrame:
    rng = np.random.default_rng(0)
    return m.StereoFrame(header=_header(), camera=_camera(w, h),
                         left=rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
                         right=rng.integers(0, 255, (h, w, 3), dtype=np.uint8))


class TestRoundTrip:
    @settings(max_examples=150, deadline=None)
    @given(hnp.arrays(dtype=st.sampled_from(sorted(WIRE_DTYPES)).map(np.dtype),
                      shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=6)))
    def test_any_wire_array(self, arr):
        out = decode_obj(encode_obj({"a": arr, "n": [arr, 3]}))
        assert out["a"].dtype == arr.dtype and out["a"].shape == arr.shape
        np.testing.assert_array_equal(out["a"], arr)
        np.testing.assert_array_equal(out["n"][0], arr)

    def test_arrays_are_views_into_the_payload(self):
        payload = encode(_stereo())
        frame = decode(payload, m.StereoFrame)
        assert not frame.left.flags.owndata and not frame.left.flags.writeable

    def test_non_contiguous_and_big_endian(self):
        a = np.arange(24, dtype=">i4").reshape(4, 6)[:, ::2]
        out = decode_obj(encode_obj({"a": a}))
        np.testing.assert_array_equal(out["a"], a)

    def test_camera_truth(self):
        f = _stereo()
        t = m.CameraTruth(header=f.header, labels=np.ones((32, 64), np.uint8), instances=np.zeros((32, 64), np.int32))
        g = decode(encode(t), m.CameraTruth)
        assert g.header == f.header
        np.testing.assert_array_equal(g.labels, t.labels)
        assert g.disparity is None
        with pytest.raises(ProtoError) as err:
            decode(encode(m.CameraTruth(header=f.header, labels=t.labels, instances=np.zeros((16, 64), np.int32))),
                   m.CameraTruth)
        assert err.value.kind == "shape"

    def test_stereo_frame_with_a_grey_right_image(self):
        f = _stereo()
        grey = np.ascontiguousarray(f.right[:, :, 0])
        g = decode(encode(m.StereoFrame(header=f.header, camera=f.camera, left=f.left, right=grey)), m.StereoFrame)
        assert g.right.shape == (32, 64) and g.left.shape == (32, 64, 3)
        np.testing.assert_array_equal(g.right, grey)

    def test_frame_info(self):
        f = _stereo()
        g = decode(encode(m.FrameInfo(header=f.header, camera=f.camera)), m.FrameInfo)
        assert g.header == f.header and g.camera == f.camera

    def test_stixel_frame(self):
        s = m.StixelFrame.from_columns(_header(), "fpht", 8, {"u": [0, 8], "distance_m": [np.inf, 12.5]},
                                       degraded=True, missing=["uon"])
        g = decode(encode(s), m.StixelFrame)
        assert len(g) == 2 and g.missing == ["uon"] and g.degraded
        assert g.rows()[1]["distance_m"] == 12.5

    def test_stixels_tentative_travels_and_a_recording_without_it_reads_as_firm(self):
        s = m.StixelFrame.from_columns(_header(), "fpht", 8, {"u": [0, 8], "tentative": [0, 1]})
        assert decode(encode(s), m.StixelFrame).tentative.tolist() == [0, 1]
        old = decode(_tamper(s, tentative=None), m.StixelFrame)  # a message from before the field
        assert old.tentative.tolist() == [0, 0] and old.tentative.dtype == np.int32

    def test_every_message_type_round_trips(self):
        msgs = [
            m.Disparity(header=_header(), camera=_camera(), disparity=np.zeros((32, 64), np.float16), input_width=128),
            m.HeatMap(header=_header(), probs=np.zeros((3, 32, 64), np.uint8)),
            m.FrameDropped(header=_header(), stage="fusion", reason="deadline"),
            m.Status(service="s", instance="i", host="h", pid=1, version="0", state="running", stamp_ns=1,
                     started_ns=0, frames_in=1, frames_out=2, frames_dropped=0, errors={"bad_message.garbage": 2},
                     latency_p50_ms=1.0, latency_p95_ms=2.0, fps=10.0, config_revision=3),
            m.ConfigUpdate(service="fusion", revision=2, config={"p_thresh": 0.5}),
            m.ConfigAck(service="fusion", instance="i", revision=2, accepted=True, config={"p_thresh": 0.5}),
        ]
        for msg in msgs:
            out = decode(encode(msg), type(msg))
            assert type(out) is type(msg)
            assert out.header == msg.header if hasattr(msg, "header") else out == msg


def _tamper(msg, **changes) -> bytes:
    """Re-encode a message's tree with some top-level entries changed or removed (None)."""
    from proto.schema import to_obj
    from proto.version import SCHEMA_VERSION

    obj = to_obj(msg)
    obj["_v"], obj["_t"] = SCHEMA_VERSION, type(msg).MESSAGE
    for k, v in changes.items():
        if v is None:
            obj.pop(k, None)
        else:
            obj[k] = v
    return encode_obj(obj)


class TestMalformed:
    def _kind(self, payload, cls=m.StereoFrame) -> str:
        with pytest.raises(ProtoError) as err:
            decode(payload, cls)
        return err.value.kind

    @pytest.mark.parametrize("payload", [b"", b"\x00", b"garbage!garbage!", bytes(range(256)) * 4,
                                         b"\xff\xff\xff\x7f" + b"x" * 20, b"\x05\x00\x00\x00" + b"\xc1" * 10])
    def test_garbage(self, payload):
        assert self._kind(payload) == "garbage"

    def test_plain_msgpack_is_not_a_message(self):
        raw = msgpack.packb({"a": 1})
        assert self._kind(len(raw).to_bytes(4, "little") + raw) == "version"

    def test_wrong_version(self):
        assert self._kind(_tamper(_stereo(), _v=99)) == "version"

    def test_wrong_type(self):
        assert self._kind(encode(m.FrameDropped(_header(), "x", "y"))) == "type"

    def test_missing_field(self):
        with pytest.raises(ProtoError, match="stereo_frame.left is missing"):
            decode(_tamper(_stereo(), left=None), m.StereoFrame)

    def test_missing_nested_field(self):
        f = _stereo()
        from proto.schema import to_obj
        cam = to_obj(f.camera)
        del cam["fx"]
        with pytest.raises(ProtoError, match=r"stereo_frame.camera.fx is missing"):
            decode(_tamper(f, camera=cam), m.StereoFrame)

    def test_wrong_dtype(self):
        f = _stereo()
        with pytest.raises(ProtoError, match="stereo_frame.left has dtype float32") as err:
            decode(_tamper(f, left=f.left.astype(np.float32)), m.StereoFrame)
        assert err.value.kind == "dtype"

    def test_wrong_rank(self):
        assert self._kind(_tamper(_stereo(), left=np.zeros((2, 2, 2, 2), np.uint8))) == "shape"

    def test_shape_that_does_not_match_the_declared_one(self):
        payload = bytearray(encode(_stereo()))
        # rewrite the first array descriptor to declare a larger shape than the bytes present
        hlen = int.from_bytes(payload[:4], "little")
        header = msgpack.unpackb(bytes(payload[4:4 + hlen]), raw=False, ext_hook=lambda c, d: msgpack.ExtType(c, d))
        ext = header["left"]
        dtype, shape, off, nbytes = msgpack.unpackb(ext.data)
        header["left"] = msgpack.ExtType(ext.code, msgpack.packb([dtype, [shape[0] * 2, shape[1], 3], off, nbytes]))
        new_header = msgpack.packb(header, use_bin_type=True)
        tampered = len(new_header).to_bytes(4, "little") + new_header + bytes(payload[4 + hlen:])
        assert self._kind(tampered) == "shape"

    def test_truncated_payload(self):
        payload = encode(_stereo())
        assert self._kind(payload[: len(payload) // 2]) == "shape"

    def test_left_right_size_mismatch(self):
        assert self._kind(_tamper(_stereo(), right=np.zeros((16, 64, 3), np.uint8))) == "shape"

    def test_non_finite_values(self):
        d = m.Disparity(header=_header(), camera=_camera(), disparity=np.full((32, 64), np.nan, np.float32))
        assert self._kind(encode(d), m.Disparity) == "non_finite"

    def test_non_finite_scalar(self):
        cam = _camera()
        from proto.schema import to_obj
        c = to_obj(cam)
        c["fx"] = float("inf")
        assert self._kind(_tamper(_stereo(), camera=c)) == "non_finite"

    def test_wrong_scalar_type(self):
        with pytest.raises(ProtoError, match="header.frame_id must be an integer"):
            decode(_tamper(_stereo(), header={"source": "s", "frame_id": "7", "stamp_ns": 1}), m.StereoFrame)

    def test_stixel_columns_of_unequal_length(self):
        s = m.StixelFrame.from_columns(_header(), "fpht", 8, {"u": [0, 8]})
        assert self._kind(_tamper(s, v_top=np.zeros(3, np.int32)), m.StixelFrame) == "shape"
        assert self._kind(_tamper(s, tentative=np.zeros(3, np.int32)), m.StixelFrame) == "shape"
