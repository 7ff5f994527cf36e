"""Built-in example shapes, generated from trimesh primitives.

These are the project's own example meshes (the files in ``../shared/meshes``
are for tests and benchmarks only). Each is closed, one body, smooth and
curved enough to need several developable patches, and small enough
(about 1 000 to 2 000 faces) to run the whole pipeline in seconds.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .errors import InputError
from .mesh import Mesh, mesh_from_arrays


def _egg() -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=3)
    v = m.vertices.copy()
    # Taper the top half: a classic egg profile, 60 mm class object.
    z = v[:, 2]
    r = 1.0 - 0.18 * z
    v[:, 0] *= r * 0.75
    v[:, 1] *= r * 0.75
    v[:, 2] *= 1.0
    return trimesh.Trimesh(v, m.faces, process=False)


def _pebble() -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=3)
    v = m.vertices.copy()
    # Flattened ellipsoid with two gentle low-frequency bumps.
    bump = 0.08 * np.sin(2.0 * v[:, 0] + 0.5) * np.cos(1.5 * v[:, 1])
    v *= (1.0 + bump)[:, None]
    v *= np.array([1.0, 0.72, 0.48])
    return trimesh.Trimesh(v, m.faces, process=False)


def _cone() -> trimesh.Trimesh:
    # A capped cone: its side is developable once cut, its base is flat.
    return trimesh.creation.cone(radius=0.5, height=1.0, sections=48)


EXAMPLES = {
    "egg": _egg,
    "pebble": _pebble,
    "cone": _cone,
}
"""Example name -> generator."""


def example_mesh(name: str) -> Mesh:
    """The built-in example ``name`` (``egg``, ``pebble`` or ``cone``) as a validated Mesh."""
    try:
        tm = EXAMPLES[name]()
    except KeyError:
        raise InputError(f"There is no built-in example '{name}'.", f"Use one of: {', '.join(EXAMPLES)}.") from None
    return mesh_from_arrays(tm.vertices, tm.faces, name=f"example-{name}")


def write_example(name: str, path) -> None:
    """Write the example as an OBJ file (through a temporary file and a rename)."""
    from .results import atomic_write_text

    mesh = example_mesh(name)
    lines = [f"# EmbroForm built-in example '{name}' (generated)"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    atomic_write_text(path, "\n".join(lines) + "\n")
