"""Deterministic safetensors writer.

The `safetensors` package serialises `__metadata__` from a hash map, so the
header (and thus the file bytes) changes from run to run. Goldens must be
byte-reproducible, so we write the (simple) format ourselves:

    u64 little-endian header length | JSON header | tensor bytes

Header keys are sorted; tensors are laid out by decreasing element size, then
by name, so every tensor starts at an offset aligned to its element size
(the header is space-padded to a multiple of 8), which lets a reader cast the
bytes in place.
"""

from __future__ import annotations

import json
import struct
from typing import Dict, Optional

import numpy as np

_DTYPES = {
    np.dtype("float64"): "F64",
    np.dtype("float32"): "F32",
    np.dtype("float16"): "F16",
    np.dtype("int64"): "I64",
    np.dtype("int32"): "I32",
    np.dtype("int16"): "I16",
    np.dtype("int8"): "I8",
    np.dtype("uint8"): "U8",
    np.dtype("bool"): "BOOL",
}


def to_numpy(t) -> np.ndarray:
    """torch.Tensor or array -> contiguous little-endian numpy array."""
    if hasattr(t, "detach"):
        t = t.detach().cpu().contiguous().numpy()
    a = np.ascontiguousarray(t)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    return a


def serialize(tensors: Dict[str, object], metadata: Optional[Dict[str, str]] = None) -> bytes:
    arrays = {name: to_numpy(t) for name, t in tensors.items()}
    for name, a in arrays.items():
        if a.dtype not in _DTYPES:
            raise TypeError(f"{name}: unsupported dtype {a.dtype}")
    order = sorted(arrays, key=lambda n: (-arrays[n].dtype.itemsize, n))

    header: Dict[str, object] = {}
    if metadata:
        for k, v in metadata.items():
            if not isinstance(v, str):
                raise TypeError(f"metadata value for {k!r} must be a string")
        header["__metadata__"] = dict(sorted(metadata.items()))
    offset = 0
    for name in order:
        a = arrays[name]
        header[name] = {"dtype": _DTYPES[a.dtype], "shape": list(a.shape),
                        "data_offsets": [offset, offset + a.nbytes]}
        offset += a.nbytes
    # sort_keys would move __metadata__; it is already first and tensors follow
    # in layout order, which is deterministic.
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    parts = [struct.pack("<Q", len(text)), text]
    parts += [arrays[name].tobytes() for name in order]
    return b"".join(parts)


def save_file(path, tensors: Dict[str, object], metadata: Optional[Dict[str, str]] = None) -> int:
    data = serialize(tensors, metadata)
    with open(path, "wb") as f:
        f.write(data)
    return len(data)


def load_file(path):
    """(tensors as numpy arrays, metadata dict) via the reference reader."""
    from safetensors import safe_open

    with safe_open(str(path), framework="numpy") as f:
        meta = f.metadata() or {}
        return {k: f.get_tensor(k) for k in f.keys()}, meta
