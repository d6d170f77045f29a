"""Declarative message schemas: dataclasses whose fields say what the wire may carry.

A message class is a dataclass decorated with :func:`message`. Scalar fields are checked against
their annotation (``int``, ``float``, ``str``, ``bool``, ``dict``, ``list[str]``, another message,
``X | None``); array fields are declared with :func:`array` (allowed dtypes, number of dimensions,
whether non-finite values are allowed). :func:`encode` and :func:`decode` add and check the schema
version and the message type, so one call validates everything.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import Any, TypeVar

import numpy as np

from proto.codec import decode_obj, encode_obj
from proto.errors import ProtoError
from proto.version import SCHEMA_VERSION

T = TypeVar("T")
_REGISTRY: dict[str, type] = {}


def message(name: str):
    """Register a dataclass as a wire message called ``name``."""

    def wrap(cls: type[T]) -> type[T]:
        cls = dataclasses.dataclass(cls)
        cls.MESSAGE = name  # type: ignore[attr-defined]
        _REGISTRY[name] = cls
        return cls

    return wrap


def array(dtypes: tuple[str, ...], ndim: tuple[int, ...], finite: bool = True, default: Any = dataclasses.MISSING):
    """Declare an ndarray field: allowed dtype names, allowed ranks, and whether NaN/inf are refused."""
    meta = {"array": {"dtypes": dtypes, "ndim": ndim, "finite": finite}}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def to_obj(msg: Any) -> dict[str, Any]:
    """Message → plain tree (arrays stay arrays)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        out[f.name] = to_obj(value) if dataclasses.is_dataclass(value) else value
    return out


def encode(msg: Any) -> bytes:
    """Serialise a message with its type name and the schema version."""
    obj = to_obj(msg)
    obj["_v"] = SCHEMA_VERSION
    obj["_t"] = type(msg).MESSAGE
    return encode_obj(obj)


def decode(payload: bytes | bytearray | memoryview, cls: type[T]) -> T:
    """Parse and validate a payload as message ``cls``; raises :class:`ProtoError`."""
    obj = decode_obj(payload)
    if not isinstance(obj, dict):
        raise ProtoError("garbage", f"payload is a {type(obj).__name__}, not a message map")
    version = obj.pop("_v", None)
    if version != SCHEMA_VERSION:
        raise ProtoError("version", f"schema version {version!r}, this build speaks {SCHEMA_VERSION}")
    name = obj.pop("_t", None)
    if name != cls.MESSAGE:  # type: ignore[attr-defined]
        raise ProtoError("type", f"message type {name!r}, expected {cls.MESSAGE!r}")  # type: ignore[attr-defined]
    return from_obj(obj, cls, cls.MESSAGE)  # type: ignore[attr-defined]


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    """The resolved field types of a message class (resolving them costs more than a decode)."""
    return typing.get_type_hints(cls)


def from_obj(obj: Any, cls: type[T], path: str) -> T:
    """Validate a plain tree against message ``cls`` (``path`` names it in errors)."""
    if not isinstance(obj, dict):
        raise ProtoError("type", f"{path} must be a map, got {type(obj).__name__}")
    hints = _hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        where = f"{path}.{f.name}"
        if f.name not in obj:
            if f.default is not dataclasses.MISSING:
                values[f.name] = f.default
                continue
            if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                values[f.name] = f.default_factory()  # type: ignore[misc]
                continue
            raise ProtoError("missing_field", f"{where} is missing")
        value = obj[f.name]
        if "array" in f.metadata:
            values[f.name] = _check_array(value, f.metadata["array"], where, hints[f.name])
        else:
            values[f.name] = _check_value(value, hints[f.name], where)
    msg = cls(**values)
    check = getattr(msg, "check", None)
    if check is not None:
        check()
    return msg


def _check_array(value: Any, spec: dict, where: str, hint: Any) -> Any:
    if value is None and _allows_none(hint):
        return None
    if not isinstance(value, np.ndarray):
        raise ProtoError("type", f"{where} must be an array, got {type(value).__name__}")
    if value.dtype.name not in spec["dtypes"]:
        raise ProtoError("dtype", f"{where} has dtype {value.dtype.name}, expected one of {list(spec['dtypes'])}")
    if value.ndim not in spec["ndim"]:
        raise ProtoError("shape", f"{where} has {value.ndim} dimensions {value.shape}, expected {list(spec['ndim'])}")
    if spec["finite"] and value.dtype.kind == "f" and not np.isfinite(value).all():
        raise ProtoError("non_finite", f"{where} holds NaN or infinite values")
    return value


def _allows_none(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in typing.get_args(hint)


def _check_value(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(args) < len(typing.get_args(hint)):
            return None
        return _check_value(value, args[0], where)
    if dataclasses.is_dataclass(hint):
        return from_obj(value, hint, where)
    if origin is list:
        if not isinstance(value, list):
            raise ProtoError("type", f"{where} must be a list, got {type(value).__name__}")
        (item,) = typing.get_args(hint) or (Any,)
        return [_check_value(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise ProtoError("type", f"{where} must be a map, got {type(value).__name__}")
        args = typing.get_args(hint)
        if args:
            return {_check_value(k, args[0], where): _check_value(v, args[1], f"{where}[{k!r}]") for k, v in value.items()}
        return value
    if hint is Any:
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProtoError("type", f"{where} must be a number, got {type(value).__name__}")
        if not np.isfinite(value):
            raise ProtoError("non_finite", f"{where} is {value}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ProtoError("type", f"{where} must be an integer, got {type(value).__name__}")
        return value
    if hint in (str, bool):
        if not isinstance(value, hint):
            raise ProtoError("type", f"{where} must be {hint.__name__}, got {type(value).__name__}")
        return value
    raise TypeError(f"schema of {where} uses unsupported annotation {hint!r}")
