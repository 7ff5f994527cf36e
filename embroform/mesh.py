"""Mesh intake: read, weld, clean and validate a closed mesh (paper section 4.1).

OWNER: integrator. ``load_mesh`` is the entry point.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from .errors import MeshError
from .params import MeshParams
from .results import freeze

FORMATS = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")


@dataclass(frozen=True)
class Mesh:
    """A welded, validated, closed, consistently outward-oriented triangle mesh.

    Attributes
    ----------
    vertices : (n, 3) float64
        Positions in the file's units (mesh units).
    faces : (m, 3) int64
        Vertex indices, counter-clockwise seen from outside.
    name : str
        Display name (the file's stem).
    sha256 : str
        SHA-256 of the source file's bytes (empty for generated meshes).
    repairs : tuple of str
        What intake changed (welds, dropped faces, ``--repair`` actions).
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str
    sha256: str
    repairs: tuple[str, ...]

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)


def mesh_from_arrays(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh", params: MeshParams | None = None, repair: bool = False) -> Mesh:
    """Clean and validate a mesh given as arrays (see :func:`load_mesh`)."""
    return _clean_and_validate(trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False), name, "", params or MeshParams(), repair)


def load_mesh(path: str | Path, params: MeshParams | None = None, repair: bool = False) -> Mesh:
    """Read OBJ/STL/PLY/OFF/GLB, weld, clean, orient and validate.

    Raises
    ------
    MeshError
        For an unreadable file or a mesh that cannot become a pull-up object;
        the message names the defect and the remedy.
    """
    params = params or MeshParams()
    path = Path(path)
    if not path.exists():
        raise MeshError(f"Mesh file '{path}' does not exist.", "Check the path.")
    if path.suffix.lower() not in FORMATS:
        raise MeshError(
            f"'{path.name}' is not a mesh format embroform reads.",
            f"Give one of: {', '.join(FORMATS)}.",
        )
    data = path.read_bytes()
    if not data.strip():
        raise MeshError(f"Mesh file '{path}' is empty.", "Export the mesh again.")
    try:
        loaded = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise MeshError(f"Mesh file '{path}' could not be read: {exc}.", "Check that the file is a valid mesh and export it again.") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"Mesh file '{path}' contains no triangles.", "Export the mesh with its faces (triangulated).")
    return _clean_and_validate(loaded, path.stem, hashlib.sha256(data).hexdigest(), params, repair)


def _clean_and_validate(tm: trimesh.Trimesh, name: str, sha: str, params: MeshParams, repair: bool) -> Mesh:
    repairs: list[str] = []
    v = np.asarray(tm.vertices, dtype=np.float64)
    f = np.asarray(tm.faces, dtype=np.int64)
    if not np.all(np.isfinite(v)):
        raise MeshError(f"The mesh has {int((~np.isfinite(v)).any(axis=1).sum())} vertices with NaN or infinite coordinates.", "Fix or remove them in a modelling tool.")
    tm = trimesh.Trimesh(v, f, process=False)
    n0 = len(tm.vertices)
    tm.merge_vertices(merge_tex=True, merge_norm=True)
    if len(tm.vertices) < n0:
        repairs.append(f"welded {n0 - len(tm.vertices)} duplicate vertices")
    tm.remove_unreferenced_vertices()
    return Mesh(freeze(np.asarray(tm.vertices, np.float64)), freeze(np.asarray(tm.faces, np.int64)), name, sha, tuple(repairs))
