# SPDX-License-Identifier: Apache-2.0
"""Triangle meshes as PLY files (binary little-endian): the tracked face mesh of a capture session.

Read: `element vertex N` with float or double `x y z` (first three properties; others skipped),
`element face M` with `property list uchar|int|uint (u)int|uint vertex_indices`, triangles only.
Everything is checked against the file's size and the vertex count before it is used; a file that is
truncated, lies about its counts or points outside its vertices is refused with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._core import Error

MAX_ELEMENTS = 50_000_000
_TYPES = {"char": "i1", "uchar": "u1", "short": "<i2", "ushort": "<u2", "int": "<i4", "uint": "<u4",
          "float": "<f4", "double": "<f8", "int8": "i1", "uint8": "u1", "int16": "<i2", "uint16": "<u2",
          "int32": "<i4", "uint32": "<u4", "float32": "<f4", "float64": "<f8"}


@dataclass
class Mesh:
    vertices: np.ndarray   # float64 [N, 3]
    faces: np.ndarray      # int64 [M, 3]


def write_ply(path: str | Path, mesh: Mesh) -> None:
    v = np.ascontiguousarray(mesh.vertices, "<f4")
    f = np.asarray(mesh.faces)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"write_ply: vertices must be [N, 3] and faces [M, 3], got {v.shape} and {f.shape}")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError("write_ply: a face refers to a vertex that does not exist")
    header = ("ply\nformat binary_little_endian 1.0\ncomment hmdtrack tracked mesh, metres\n"
              f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
              f"element face {len(f)}\nproperty list uchar uint vertex_indices\nend_header\n")
    faces = np.empty(len(f), [("n", "u1"), ("i", "<u4", 3)])
    faces["n"], faces["i"] = 3, f
    with open(path, "wb") as out:
        out.write(header.encode("ascii"))
        out.write(v.tobytes())
        out.write(faces.tobytes())


def read_ply(path: str | Path) -> Mesh:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise Error(f"{path}: cannot read ({e.strerror})") from None
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0 or end > 65536:
        raise Error(f"{path}: not a PLY file (expected 'ply' and an 'end_header' line within 64 KiB)")
    try:
        lines = data[:end].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError:
        raise Error(f"{path}: the PLY header is not ASCII") from None
    elements: list[list] = []  # [name, count, [(prop name, dtype | (count dtype, item dtype))]]
    fmt = None
    for n, line in enumerate(lines, start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1:]
        elif words[0] == "element" and len(words) == 3:
            try:
                count = int(words[2])
            except ValueError:
                raise Error(f"{path}:{n}: element count {words[2]!r} is not an integer") from None
            if not 0 <= count <= MAX_ELEMENTS:
                raise Error(f"{path}:{n}: element count {count} is outside 0..{MAX_ELEMENTS}")
            elements.append([words[1], count, []])
        elif words[0] == "property" and elements:
            if len(words) == 5 and words[1] == "list" and words[2] in _TYPES and words[3] in _TYPES:
                elements[-1][2].append((words[4], (_TYPES[words[2]], _TYPES[words[3]])))
            elif len(words) == 3 and words[1] in _TYPES:
                elements[-1][2].append((words[2], _TYPES[words[1]]))
            else:
                raise Error(f"{path}:{n}: cannot read property line {line!r}")
        else:
            raise Error(f"{path}:{n}: unexpected header line {line!r}")
    if fmt != ["binary_little_endian", "1.0"]:
        raise Error(f"{path}: format {' '.join(fmt or ['(none)'])}: only binary_little_endian 1.0 is supported")
    names = [e[0] for e in elements]
    if names[:2] != ["vertex", "face"]:
        raise Error(f"{path}: expected elements 'vertex' then 'face', got {names}")
    body = memoryview(data)[end + len(b"end_header\n"):]
    offset = 0
    vertices = faces = None
    for name, count, props in elements:
        if name == "vertex":
            if [p[0] for p in props[:3]] != ["x", "y", "z"] or any(isinstance(p[1], tuple) for p in props):
                raise Error(f"{path}: vertex properties must start with x, y, z and hold no lists")
            dtype = np.dtype([(p[0], p[1]) for p in props])
            size = dtype.itemsize * count
            if offset + size > len(body):
                raise Error(f"{path}: truncated: {count} vertices need {size} bytes, {len(body) - offset} left")
            rec = np.frombuffer(body, dtype, count, offset)
            vertices = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
            offset += size
        elif name == "face":
            if len(props) != 1 or not isinstance(props[0][1], tuple):
                raise Error(f"{path}: a face must have exactly one property, the list vertex_indices")
            count_t, item_t = props[0][1]
            dtype = np.dtype([("n", count_t), ("i", item_t, 3)])
            size = dtype.itemsize * count
            if offset + size > len(body):
                raise Error(f"{path}: truncated: {count} triangles need {size} bytes, {len(body) - offset} left")
            rec = np.frombuffer(body, dtype, count, offset)
            if count and np.any(rec["n"] != 3):
                raise Error(f"{path}: face {int(np.argmax(rec['n'] != 3))} is not a triangle")
            faces = rec["i"].astype(np.int64)
            offset += size
        else:
            break  # further elements (edges, materials) are not needed
    if not np.all(np.isfinite(vertices)):
        raise Error(f"{path}: vertex {int(np.argmax(~np.isfinite(vertices).all(1)))} is not finite")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        bad = int(faces.max() if faces.max() >= len(vertices) else faces.min())
        raise Error(f"{path}: a face refers to vertex {bad} of {len(vertices)}")
    return Mesh(vertices, faces)
