"""msgpack codec with zero-copy numpy arrays.

A payload is one msgpack map (the *header*) followed by the raw bytes of every array it refers
to. In the header an array is the ext value ``ARRAY_EXT`` holding ``[dtype, shape, offset,
nbytes]``; ``offset`` counts from the end of the header and every buffer starts 64-byte aligned.
Decoding returns read-only ``np.frombuffer`` views into the payload: no array bytes are copied.

Example:
    >>> import numpy as np
    >>> obj = decode_obj(encode_obj({"a": np.arange(6, dtype=np.uint8).reshape(2, 3)}))
    >>> obj["a"].shape, obj["a"].dtype.name
    ((2, 3), 'uint8')
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

from proto.errors import ProtoError

ARRAY_EXT = 7
_ALIGN = 64
# dtypes allowed on the wire; anything else is refused both ways
WIRE_DTYPES = frozenset(
    ["bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "int64", "float16", "float32", "float64"]
)


def encode_obj(obj: Any) -> bytes:
    """Encode a tree of dicts/lists/scalars/ndarrays into one payload."""
    buffers: list[memoryview] = []
    offset = 0

    def default(value: Any) -> Any:
        nonlocal offset
        if isinstance(value, np.ndarray):
            if value.dtype.name not in WIRE_DTYPES:
                raise TypeError(f"dtype {value.dtype} cannot go on the wire")
            arr = value if value.flags.c_contiguous else value.copy(order="C")
            if arr.dtype.byteorder == ">":
                arr = arr.astype(arr.dtype.newbyteorder("<"))
            pad = (-offset) % _ALIGN
            if pad:
                buffers.append(memoryview(bytes(pad)))
                offset += pad
            meta = msgpack.packb([arr.dtype.name, list(arr.shape), offset, arr.nbytes])
            buffers.append(memoryview(arr.reshape(-1).view(np.uint8)))
            offset += arr.nbytes
            return msgpack.ExtType(ARRAY_EXT, meta)
        if isinstance(value, np.generic):
            return value.item()
        raise TypeError(f"cannot encode {type(value).__name__}")

    header = msgpack.packb(obj, default=default, use_bin_type=True)
    # the header length prefix lets the decoder find the buffer section without re-parsing
    prefix = len(header).to_bytes(4, "little")
    return b"".join([prefix, header, *buffers])


def decode_obj(payload: bytes | bytearray | memoryview) -> Any:
    """Decode a payload written by :func:`encode_obj`; raises :class:`ProtoError` on garbage."""
    view = memoryview(payload)
    if view.nbytes < 5:
        raise ProtoError("garbage", f"payload of {view.nbytes} bytes is too short")
    hlen = int.from_bytes(view[:4], "little")
    if hlen <= 0 or 4 + hlen > view.nbytes:
        raise ProtoError("garbage", f"header length {hlen} does not fit a payload of {view.nbytes} bytes")
    body = view[4 + hlen :]

    def ext_hook(code: int, data: bytes) -> Any:
        if code != ARRAY_EXT:
            raise ProtoError("garbage", f"unknown ext type {code}")
        try:
            dtype, shape, off, nbytes = msgpack.unpackb(data)
        except Exception as exc:  # noqa: BLE001 - any failure here is a malformed descriptor
            raise ProtoError("garbage", f"bad array descriptor: {exc}") from None
        if dtype not in WIRE_DTYPES:
            raise ProtoError("dtype", f"dtype {dtype!r} is not a wire dtype")
        if not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0 for s in shape):
            raise ProtoError("shape", f"bad shape {shape!r}")
        dt = np.dtype(dtype).newbyteorder("<")
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        if count * dt.itemsize != nbytes:
            raise ProtoError("shape", f"shape {shape} of {dtype} needs {count * dt.itemsize} bytes, descriptor says {nbytes}")
        if off < 0 or off + nbytes > body.nbytes:
            raise ProtoError("shape", f"array bytes [{off}, {off + nbytes}) run past the payload ({body.nbytes})")
        arr = np.frombuffer(body, dtype=dt, count=count, offset=off)
        return arr.reshape(tuple(shape))

    try:
        return msgpack.unpackb(view[4 : 4 + hlen], ext_hook=ext_hook, raw=False, strict_map_key=True)
    except ProtoError:
        raise
    except Exception as exc:  # noqa: BLE001 - msgpack raises many types for bad input
        raise ProtoError("garbage", f"not a msgpack header: {type(exc).__name__}: {exc}") from None
