"""Saving and loading stage results (JSON plus ``.npz`` for arrays).

A stage result is a frozen dataclass whose fields are JSON values, numpy
arrays, nested result dataclasses, or tuples of any of these. ``save_result``
writes ``NAME.json`` (the structure, with arrays replaced by references) and
``NAME.npz`` (the arrays) side by side; ``load_result`` reads them back into
the same type. Both files are written to a temporary name and renamed, so a
crash never leaves a half-written result.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import tempfile
import typing
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

FORMAT_VERSION = 1


def _encode(value: Any, arrays: dict[str, np.ndarray], path: str) -> Any:
    if isinstance(value, np.ndarray):
        key = path or "root"
        arrays[key] = value
        return {"__array__": key}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {"__type__": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = _encode(getattr(value, f.name), arrays, f"{path}.{f.name}" if path else f.name)
        return out
    if isinstance(value, tuple | list):
        return {"__seq__": [_encode(v, arrays, f"{path}.{i}") for i, v in enumerate(value)]}
    if isinstance(value, dict):
        return {"__map__": {str(k): _encode(v, arrays, f"{path}.{k}") for k, v in value.items()}}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float | int | str | bool) or value is None:
        return value
    raise TypeError(f"cannot save value of type {type(value).__name__} at '{path}'")


def _decode(data: Any, hint: Any, arrays: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if isinstance(data, dict) and "__array__" in data:
        return np.asarray(arrays[data["__array__"]])
    if isinstance(data, dict) and "__seq__" in data:
        items = data["__seq__"]
        if origin is tuple and args:
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(_decode(v, args[0], arrays) for v in items)
            return tuple(_decode(v, a, arrays) for v, a in zip(items, args, strict=False))
        if origin is list and args:
            return [_decode(v, args[0], arrays) for v in items]
        return tuple(_decode(v, Any, arrays) for v in items)
    if isinstance(data, dict) and "__map__" in data:
        vtype = args[1] if origin is dict and len(args) == 2 else Any
        return {k: _decode(v, vtype, arrays) for k, v in data["__map__"].items()}
    if isinstance(data, dict) and "__type__" in data:
        cls = _resolve_dataclass(hint, data["__type__"])
        hints = typing.get_type_hints(cls)
        kwargs = {
            f.name: _decode(data[f.name], hints.get(f.name, Any), arrays)
            for f in dataclasses.fields(cls)
            if f.name in data and f.init
        }
        return cls(**kwargs)
    return data


def _resolve_dataclass(hint: Any, name: str) -> type:
    candidates = [hint, *typing.get_args(hint)]
    for c in candidates:
        if isinstance(c, type) and dataclasses.is_dataclass(c) and c.__name__ == name:
            return c
    raise TypeError(f"cannot load a '{name}' where {hint!r} was expected")


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    _atomic_write(Path(path), data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    _atomic_write(Path(path), text.encode("utf-8"))


def save_result(result: Any, directory: str | os.PathLike[str], name: str) -> list[Path]:
    """Save a frozen result dataclass as ``name.json`` (+ ``name.npz``).

    Returns the paths written.
    """
    directory = Path(directory)
    arrays: dict[str, np.ndarray] = {}
    doc = {"format": FORMAT_VERSION, "type": type(result).__name__, "data": _encode(result, arrays, "")}
    written = []
    if arrays:
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        _atomic_write(directory / f"{name}.npz", buf.getvalue())
        written.append(directory / f"{name}.npz")
    _atomic_write(directory / f"{name}.json", json.dumps(doc, indent=1).encode("utf-8"))
    written.insert(0, directory / f"{name}.json")
    return written


def load_result(cls: type[T], directory: str | os.PathLike[str], name: str) -> T:
    """Load a result saved by :func:`save_result` as an instance of ``cls``."""
    directory = Path(directory)
    doc = json.loads((directory / f"{name}.json").read_text("utf-8"))
    if doc.get("type") != cls.__name__:
        raise TypeError(f"{directory / name}.json holds a {doc.get('type')}, not a {cls.__name__}")
    npz_path = directory / f"{name}.npz"
    if npz_path.exists():
        with np.load(npz_path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    else:
        arrays = {}
    return _decode(doc["data"], cls, arrays)


def freeze(a: np.ndarray) -> np.ndarray:
    """Make an array read-only (results are immutable) and return it."""
    a = np.asarray(a)
    a.setflags(write=False)
    return a
