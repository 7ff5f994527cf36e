"""Shared checks and mesh makers for the geometry tests."""

from __future__ import annotations

import numpy as np
import trimesh

from embroform.mesh import Mesh, mesh_from_arrays
from embroform.segment.topology import build_topology, chart_shape


def primitive(kind: str, **kw) -> Mesh:
    """A closed trimesh primitive as a project ``Mesh``."""
    make = {
        "box": lambda: trimesh.creation.box(kw.get("extents", (1.0, 2.0, 3.0))),
        "cylinder": lambda: trimesh.creation.cylinder(kw.get("radius", 0.5), kw.get("height", 2.0), sections=kw.get("sections", 24)),
        "cone": lambda: trimesh.creation.cone(kw.get("radius", 0.5), kw.get("height", 1.5), sections=kw.get("sections", 24)),
        "icosphere": lambda: trimesh.creation.icosphere(kw.get("subdivisions", 2)),
        "capsule": lambda: trimesh.creation.capsule(kw.get("height", 1.0), kw.get("radius", 0.5), count=kw.get("count", (16, 16))),
        "torus": lambda: trimesh.creation.torus(1.0, 0.35, major_sections=kw.get("major", 24), minor_sections=kw.get("minor", 8)),
    }[kind]()
    return mesh_from_arrays(make.vertices, make.faces, name=kind)


def perturbed(mesh: Mesh, amount: float, seed: int) -> Mesh:
    """Move every vertex randomly by up to ``amount`` times the shortest edge length.

    Relative to the shortest edge so that sliver triangles (a coarse
    cylinder's sides) keep their shape and the mesh stays a recognisable,
    valid closed surface.
    """
    topo = build_topology(mesh.vertices, mesh.faces)
    rng = np.random.default_rng(seed)
    step = amount * float(topo.edge_lengths.min())
    v = mesh.vertices + rng.uniform(-step, step, size=mesh.vertices.shape)
    return mesh_from_arrays(v, mesh.faces, name=mesh.name + "-perturbed")


def assert_all_disks(mesh: Mesh, labels: np.ndarray) -> None:
    topo = build_topology(mesh.vertices, mesh.faces)
    assert labels.shape == (len(mesh.faces),)
    assert labels.min() == 0
    for r in range(int(labels.max()) + 1):
        shape = chart_shape(topo, labels == r)
        assert shape.is_disk, f"patch {r} {shape.defect()}"


def signed_area(uv: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = uv[tris[:, 0]], uv[tris[:, 1]], uv[tris[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def polygon_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
