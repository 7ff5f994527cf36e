"""Mesh intake: read, weld, clean and validate a closed mesh (paper section 4.1).

``load_mesh`` reads OBJ, STL, PLY, OFF and GLB through trimesh, welds vertices
by position (OBJ files with UV seams become one body), drops degenerate and
duplicate faces, orients the faces consistently outward, and refuses with one
clear :class:`~embroform.errors.MeshError` what cannot become a pull-up
object: open surfaces (holes), several bodies, non-manifold edges or
vertices, zero volume, NaN/infinite coordinates, empty or unreadable files,
or more faces than ``MeshParams.max_faces``. With ``repair=True`` the safe
repairs are applied first (keep the largest body, fill small holes, part
surface sheets that touch at a vertex) and listed in ``Mesh.repairs``.

A crumpled mesh (about half its vertices saddles, as heavily decimated meshes
are) is then Loop-subdivided until it is smooth enough to flatten into
packable patches (``MeshParams.subdivide``, automatic by default); how far the
surface moved is measured and reported.
"""

from __future__ import annotations

import hashlib
import io
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from .errors import MeshError
from .params import MeshParams
from .results import freeze
from .segment.topology import vertex_angle_sums

FORMATS = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
MAX_COORDINATE = 1e9
"""Largest coordinate magnitude intake accepts, in file units (a kilometre in micrometres);
beyond it the squared lengths the checks use lose all precision."""
REPAIR_HINT = (
    "Run again with --repair to keep the largest body, fill small holes and part surface sheets that touch "
    "at a vertex, or fix the mesh in a "
    "modelling tool (for example Blender: Select All, Mesh > Clean Up > Merge by Distance and Fill Holes, "
    "and Separate > By Loose Parts to remove extra bodies)."
)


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
        What intake changed (welds, dropped faces, ``--repair`` actions,
        subdivision).
    subdivisions : int
        Loop subdivision levels applied to the file's mesh (see
        ``MeshParams.subdivide``).
    deviation, deviation_mean : float
        After subdivision: the two-sided largest and mean distance between
        the subdivided surface and the file's (each one's vertices to the
        other surface), as fractions of the largest dimension (0 when not
        subdivided).
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str
    sha256: str
    repairs: tuple[str, ...]
    subdivisions: int = 0
    deviation: float = 0.0
    deviation_mean: float = 0.0

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    @property
    def extent(self) -> np.ndarray:
        """(3,) float64: size of the axis-aligned bounding box."""
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)

    @property
    def max_dimension(self) -> float:
        """Largest bounding-box dimension, in mesh units."""
        return float(self.extent.max())

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)


# ------------------------------------------------------------------ entry points


def load_mesh(path: str | Path, params: MeshParams | None = None, repair: bool = False) -> Mesh:
    """Read a mesh file, weld, clean, orient and validate it.

    Parameters
    ----------
    path : path
        OBJ, STL, PLY, OFF or GLB/GLTF file.
    params : MeshParams, optional
    repair : bool
        Apply the safe repairs (keep the largest body, fill small holes, part sheets touching at a vertex).

    Raises
    ------
    MeshError
        For an unreadable file or a mesh that cannot become a pull-up object;
        the message names each defect and where, and the hint the remedy.
    """
    params = params or MeshParams()
    path = Path(path)
    if not path.exists():
        raise MeshError(f"Mesh file '{path}' does not exist.", "Check the path and the file name.")
    if path.is_dir():
        raise MeshError(f"'{path}' is a folder, not a mesh file.", "Give one mesh file (OBJ, STL, PLY, OFF or GLB).")
    if not path.is_file():
        raise MeshError(
            f"'{path}' is not a regular file (a pipe, socket or device): a mesh cannot be read from it.",
            "Save the mesh to a file and give that file.",
        )
    if path.suffix.lower() not in FORMATS:
        raise MeshError(
            f"'{path.name}' is not in a mesh format embroform reads.",
            f"Give a file ending in one of: {', '.join(FORMATS)}.",
        )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MeshError(f"Mesh file '{path}' could not be read: {exc.strerror}.", "Check the file's permissions.") from exc
    if not data.strip():
        raise MeshError(f"Mesh file '{path}' is empty.", "Export the mesh again.")
    kind = path.suffix.lower().lstrip(".")
    try:
        if kind == "gltf":  # its buffers are separate files beside it
            loaded = trimesh.load(path, process=False, force="mesh")
        else:  # from the bytes already read: the file's name need not be valid UTF-8
            loaded = trimesh.load(io.BytesIO(data), file_type=kind, process=False, force="mesh")
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for corrupt files
        raise MeshError(
            f"Mesh file '{path}' could not be read as {kind.upper()}: {exc}.",
            "Check that the file is a valid mesh and export it again.",
        ) from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(
            f"Mesh file '{path}' contains no triangles that could be read as {kind.upper()}.",
            "Export the mesh with its faces (triangulated), not only points or lines; if the file is in "
            "another format than its extension says, give it that format's extension.",
        )
    name = os.fsencode(path.stem).decode("utf-8", "replace")
    mesh = clean_and_validate(loaded.vertices, loaded.faces, name, hashlib.sha256(data).hexdigest(), params, repair)
    return subdivide_crumpled(mesh, params)


def mesh_from_arrays(
    vertices: np.ndarray,
    faces: np.ndarray,
    name: str = "mesh",
    params: MeshParams | None = None,
    repair: bool = False,
) -> Mesh:
    """Clean and validate a mesh given as arrays (see :func:`load_mesh`).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    """
    params = params or MeshParams()
    return subdivide_crumpled(clean_and_validate(vertices, faces, name, "", params, repair), params)


def subdivide_crumpled(mesh: Mesh, params: MeshParams) -> Mesh:
    """Loop-subdivide a crumpled mesh (or as many levels as ``params.subdivide`` asks).

    A heavily decimated mesh is crumpled: about half its vertices are saddles,
    so every developable patch has a spiky outline and curls into its
    neighbours when flattened, and no layout is free of overlap. Loop
    subdivision replaces the facets by a smooth surface close to them; its
    distance from the input is measured and kept in ``Mesh.deviation``.

    Parameters
    ----------
    mesh : Mesh
        A validated mesh (closed and manifold, so Loop's rules apply everywhere).
    params : MeshParams
        ``subdivide`` (``None`` for automatic), the saddle fractions that
        start and stop the automatic subdivision, ``max_auto_subdivide``,
        ``auto_subdivide_max_faces`` and ``max_faces``.

    Returns
    -------
    Mesh
        The same mesh when nothing is to be done, else the subdivided one with
        a line in ``repairs``.

    Raises
    ------
    MeshError
        If the requested levels would exceed ``max_faces``.
    """
    before = saddle_fraction(mesh)
    if params.subdivide is None:
        if before <= params.crumpled_saddle_fraction:
            return mesh
        levels, target = params.max_auto_subdivide, params.smooth_saddle_fraction
        face_cap = min(params.max_faces, params.auto_subdivide_max_faces)
    else:
        face_cap = params.max_faces
        levels, target = params.subdivide, -1.0
        if mesh.n_faces * 4**levels > params.max_faces:
            raise MeshError(
                f"{levels} subdivision levels would give the mesh '{mesh.name}' {mesh.n_faces * 4**levels} faces, "
                f"more than the limit of {params.max_faces}.",
                "Ask for fewer levels (--subdivide), or raise mesh.max_faces.",
            )
    v, f = mesh.vertices, mesh.faces
    done, after = 0, before
    while done < levels and after > target and len(f) * 4 <= face_cap:
        v, f = trimesh.remesh.subdivide_loop(v, f, iterations=1)
        done += 1
        after = _saddle_fraction(v, f)
    if done == 0:
        return mesh
    worst, mean = surface_deviation(mesh.vertices, mesh.faces, v, f)
    deviation, deviation_mean = worst / mesh.max_dimension, mean / mesh.max_dimension
    note = (
        f"Loop-subdivided {done} time{'s' if done > 1 else ''} ({len(f)} faces): saddle vertices "
        f"{before:.0%} -> {after:.1%}; the surface moved by {deviation_mean:.2%} of the size on average, "
        f"{deviation:.2%} at most (at sharp tips)"
    )
    if params.subdivide is None and after > target:
        note += f"; stopped short of {target:.0%} saddles by the {face_cap} face limit"
    return replace(
        mesh,
        vertices=freeze(np.asarray(v, np.float64)),
        faces=freeze(np.asarray(f, np.int64)),
        repairs=(*mesh.repairs, note),
        subdivisions=done,
        deviation=float(deviation),
        deviation_mean=float(deviation_mean),
    )


def surface_deviation(v0: np.ndarray, f0: np.ndarray, v1: np.ndarray, f1: np.ndarray) -> tuple[float, float]:
    """Largest and mean distance from either surface's vertices to the other surface (mesh units)."""
    a = trimesh.Trimesh(v0, f0, process=False)
    b = trimesh.Trimesh(v1, f1, process=False)
    _, d01, _ = trimesh.proximity.closest_point(b, v0)
    _, d10, _ = trimesh.proximity.closest_point(a, v1)
    both = np.concatenate([d01, d10])
    return float(both.max()), float(both.mean())


# ------------------------------------------------------------------ cleaning


def clean_and_validate(vertices, faces, name: str, sha: str, params: MeshParams, repair: bool) -> Mesh:
    """The intake steps on raw arrays; returns a valid ``Mesh`` or raises ``MeshError``."""
    repairs: list[str] = []
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"The mesh '{name}' is not a triangle mesh (vertices {v.shape}, faces {f.shape}).", "Triangulate it before export.")
    f = f.astype(np.int64)
    if len(f) == 0:
        raise MeshError(f"The mesh '{name}' has no faces.", "Export the mesh with its faces.")
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"The mesh '{name}' has faces that refer to missing vertices.", "Export the mesh again.")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        used = np.unique(f)
        n_bad_used = int(bad[used].sum())
        if n_bad_used:
            raise MeshError(
                f"The mesh '{name}' has {n_bad_used} vertices with NaN or infinite coordinates "
                f"(first at vertex {int(np.flatnonzero(bad)[0])}).",
                "Fix or delete those vertices in a modelling tool.",
            )
    used = np.unique(f)
    too_far = np.abs(v[used]).max(axis=1) > MAX_COORDINATE
    if too_far.any():
        first = int(used[np.flatnonzero(too_far)[0]])
        raise MeshError(
            f"The mesh '{name}' has {int(too_far.sum())} vertices with coordinates beyond "
            f"{MAX_COORDINATE:.0e} units (the first, vertex {first}, at {_fmt_point(v[first])}): "
            "they are corrupt or in the wrong units.",
            "Fix or delete those vertices in a modelling tool, or export the mesh in smaller units.",
        )
    if len(f) > params.max_faces:
        raise MeshError(
            f"The mesh '{name}' has {len(f)} faces, more than the limit of {params.max_faces}.",
            "Decimate it first (for example Blender's Decimate modifier); the pipeline needs far fewer "
            "faces than a scan has, about 2 000 to 20 000.",
        )

    # Weld by position. Tolerance relative to the size so units do not matter.
    diag = float(np.linalg.norm(np.nanmax(v[np.unique(f)], axis=0) - np.nanmin(v[np.unique(f)], axis=0)))
    if diag <= 0:
        raise MeshError(f"The mesh '{name}' has zero size: all vertices coincide.", "Export the real geometry.")
    tol = params.weld_tolerance * diag
    key = np.round(v / tol).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    n_merged = len(v) - len(first)
    v = v[first]
    f = inverse[f]
    if n_merged:
        repairs.append(f"welded {n_merged} coincident vertices")

    # Degenerate faces: repeated vertex or zero area.
    rep = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    degenerate = rep | (area2 <= (diag * 1e-12) ** 2)
    if degenerate.any():
        f = f[~degenerate]
        repairs.append(f"dropped {int(degenerate.sum())} degenerate faces")
    # Duplicate faces (same vertex set, either orientation).
    _, keep = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    if len(keep) < len(f):
        repairs.append(f"dropped {len(f) - len(keep)} duplicate faces")
        f = f[np.sort(keep)]
    if len(f) == 0:
        raise MeshError(f"The mesh '{name}' has only degenerate faces.", "Export the real geometry.")

    if repair:
        f, v, fixes = _repair(v, f, diag, params)
        repairs.extend(fixes)

    _check_topology(v, f, name, diag, repaired=repair, hole_limit=params.repair_max_hole_fraction * diag)

    # Orientation: consistent winding, then outward (positive volume).
    tm = trimesh.Trimesh(v, f, process=False)
    tm.remove_unreferenced_vertices()
    if not tm.is_winding_consistent:
        trimesh.repair.fix_winding(tm)
        if not tm.is_winding_consistent:
            raise MeshError(
                f"The mesh '{name}' is not orientable (its faces cannot all face outward, like a Klein bottle).",
                "It cannot be cut from a sheet with a face side; rebuild it as a closed solid.",
            )
        repairs.append("made face winding consistent")
    volume = float(tm.volume)
    if abs(volume) <= 1e-9 * diag**3:
        raise MeshError(
            f"The mesh '{name}' encloses no volume ({volume:.3g} cubic units): it is flat or folded onto itself.",
            "A pull-up object needs a closed solid shape.",
        )
    if volume < 0:
        tm.invert()
        repairs.append("turned faces outward")
    _check_genus(tm, name)
    return Mesh(freeze(np.asarray(tm.vertices, np.float64)), freeze(np.asarray(tm.faces, np.int64)), name, sha, tuple(repairs))


SADDLE_EXCESS_DEG = 10.0
"""A vertex whose face angles sum to more than 360 degrees plus this is counted as a saddle."""

PACKABLE_SADDLE_FRACTION = MeshParams.crumpled_saddle_fraction
"""Above this fraction of saddle vertices, flattened patches tend to curl into their
neighbours (the meshes that pack here have under 5 %; decimated-knight.off has 49 %)."""


def saddle_fraction(mesh: Mesh, excess_deg: float = SADDLE_EXCESS_DEG) -> float:
    """Fraction of the mesh's vertices whose face angles sum to over 360 + ``excess_deg`` degrees."""
    return _saddle_fraction(mesh.vertices, mesh.faces, excess_deg)


def _saddle_fraction(vertices: np.ndarray, faces: np.ndarray, excess_deg: float = SADDLE_EXCESS_DEG) -> float:
    """:func:`saddle_fraction` of raw arrays (for meshes being built)."""
    sums = vertex_angle_sums(vertices, faces)
    return float((np.degrees(sums) > 360.0 + excess_deg).mean()) if len(sums) else 0.0


def saddle_advice(mesh: Mesh) -> str:
    """A sentence for an unpackable layout when the mesh is mostly saddles, else ''."""
    frac = saddle_fraction(mesh)
    if frac <= PACKABLE_SADDLE_FRACTION:
        return ""
    return (
        f"This mesh is crumpled: {frac:.0%} of its vertices are saddles (face angles summing to more than "
        f"{360 + SADDLE_EXCESS_DEG:g} degrees; meshes that pack have under 5 %), so its flattened patches curl "
        "into their neighbours and splitting rarely helps. Leave the mesh's subdivision automatic (or ask for it "
        "with --subdivide 2), which smooths it (the surface moves a fraction of a percent of the size on average, "
        "a few percent at sharp tips), or use a smoother mesh of the shape."
    )


def _edge_table(f: np.ndarray):
    """Undirected edges with the count of faces using each."""
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv, counts = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    return e, uniq, inv.reshape(-1), counts


def _boundary_loops(f: np.ndarray) -> list[np.ndarray]:
    """Vertex loops of the open boundary (edges used by one face)."""
    _, uniq, _, counts = _edge_table(f)
    bnd = uniq[counts == 1]
    if len(bnd) == 0:
        return []
    # Orient boundary edges by their face so loops can be walked.
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    und = np.sort(directed, axis=1)
    bset = {tuple(x) for x in bnd.tolist()}
    nxt: dict[int, list[int]] = {}
    for (a, b), (sa, sb) in zip(directed.tolist(), und.tolist(), strict=True):
        if (sa, sb) in bset:
            nxt.setdefault(a, []).append(b)
    loops = []
    used: set[tuple[int, int]] = set()
    for start in list(nxt):
        for b0 in nxt[start]:
            if (start, b0) in used:
                continue
            loop = [start]
            a, b = start, b0
            while (a, b) not in used:
                used.add((a, b))
                loop.append(b)
                cand = [c for c in nxt.get(b, []) if (b, c) not in used]
                if not cand:
                    break
                a, b = b, cand[0]
            if loop[-1] == loop[0]:
                loop.pop()
            loops.append(np.asarray(loop, np.int64))
    return loops


def _components(f: np.ndarray) -> np.ndarray:
    """(m,) int: body index of each face (connected through shared edges)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    _, _, inv, _ = _edge_table(f)
    m = len(f)
    face_of = np.tile(np.arange(m), 3)
    order = np.argsort(inv, kind="stable")
    inv_s, face_s = inv[order], face_of[order]
    same = inv_s[1:] == inv_s[:-1]
    a, b = face_s[:-1][same], face_s[1:][same]
    g = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
    _, labels = connected_components(g, directed=False)
    return labels


def _nonmanifold_vertices(f: np.ndarray, n_vertices: int) -> np.ndarray:
    """Vertices whose incident faces form more than one fan (bow-tie vertices)."""
    fans = np.zeros(n_vertices, np.int64)
    np.add.at(fans, _vertex_fans(f)[0][:, 0], 1)
    return np.flatnonzero(fans > 1)


def _split_bowties(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Each fan of a bow-tie vertex given its own copy of the vertex: the sheets that touched there part.

    Returns the vertices (the copies appended, at the same positions), the
    faces and the number of copies made.
    """
    pairs, of_corner = _vertex_fans(f)
    first = np.r_[True, pairs[1:, 0] != pairs[:-1, 0]]  # the first fan of each vertex keeps it
    index = np.where(first, pairs[:, 0], len(v) + np.cumsum(~first) - 1)
    return np.vstack([v, v[pairs[~first, 0]]]), index[of_corner].reshape(-1, 3), int((~first).sum())


def _vertex_fans(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each (vertex, fan) pair once, sorted by vertex, and the pair of each face corner ((3m,) int)."""
    pairs, inverse = np.unique(np.stack([f.reshape(-1), _corner_fans(f)], axis=1), axis=0, return_inverse=True)
    return pairs, inverse.reshape(-1)


def _corner_fans(f: np.ndarray) -> np.ndarray:
    """(3m,) int: the fan of each face corner (corners of one vertex whose faces share an edge at it are one fan)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    m = len(f)
    # Face-corner graph: corners of the same vertex connect when their faces
    # share an edge that contains the vertex.
    rows, cols = [], []
    edges = {}
    for fi, tri in enumerate(f.tolist()):
        for k in range(3):
            a, b = tri[k], tri[(k + 1) % 3]
            edges.setdefault((min(a, b), max(a, b)), []).append((fi, k, (k + 1) % 3))
    for (a, b), uses in edges.items():
        for i in range(len(uses)):
            for j in range(i + 1, len(uses)):
                fi, ka, kb = uses[i]
                fj, la, lb = uses[j]
                ci = {f[fi, ka]: 3 * fi + ka, f[fi, kb]: 3 * fi + kb}
                cj = {f[fj, la]: 3 * fj + la, f[fj, lb]: 3 * fj + lb}
                for vtx in (a, b):
                    rows.append(ci[vtx])
                    cols.append(cj[vtx])
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * m, 3 * m))
    return connected_components(g, directed=False)[1]


def _fmt_point(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in p) + ")"


def _check_topology(v: np.ndarray, f: np.ndarray, name: str, diag: float, repaired: bool = False, hole_limit: float = 0.0) -> None:
    defects: list[str] = []
    _, uniq, _, counts = _edge_table(f)
    nm = uniq[counts > 2]
    if len(nm):
        where = _fmt_point(v[nm[0]].mean(axis=0))
        defects.append(f"{len(nm)} non-manifold edges shared by more than two faces (the first near {where})")
    loops = _boundary_loops(f) if (counts == 1).any() else []
    if loops:
        lengths = [float(np.linalg.norm(v[lp] - v[np.roll(lp, -1)], axis=1).sum()) for lp in loops]
        longest = int(np.argmax(lengths))
        near = _fmt_point(v[loops[longest]].mean(axis=0))
        if len(loops) == 1:
            what = f"1 hole with a boundary {lengths[0]:.4g} units long, near {near}"
        else:
            what = (
                f"{len(loops)} holes with boundaries {sum(lengths):.4g} units long in total "
                f"(the longest {lengths[longest]:.4g}, near {near})"
            )
        defects.append(f"it is not closed: {what}; the mesh is {diag:.4g} units across")
    bodies = _components(f)
    n_bodies = int(bodies.max()) + 1
    if n_bodies > 1:
        sizes = np.bincount(bodies)
        defects.append(f"it has {n_bodies} separate bodies (faces per body: {', '.join(map(str, sorted(sizes.tolist(), reverse=True)[:6]))}{'...' if n_bodies > 6 else ''})")
    if not len(nm):
        nmv = _nonmanifold_vertices(f, len(v))
        if len(nmv):
            defects.append(f"{len(nmv)} non-manifold vertices where separate surface sheets touch at one point (the first at {_fmt_point(v[nmv[0]])})")
    if defects:
        if repaired:
            hint = (
                f"--repair kept the largest body and filled holes shorter than {hole_limit:.4g} units; "
                "what is left needs a modelling tool (for example Blender: Mesh > Clean Up > Fill Holes, "
                "and Mesh > Clean Up > Merge by Distance for non-manifold parts)."
            )
        else:
            hint = REPAIR_HINT
        raise MeshError(
            f"The mesh '{name}' cannot become a pull-up object: " + "; ".join(defects) + ".",
            "A pull-up object is cut from one sheet that closes into one watertight body. " + hint,
        )


def genus(faces: np.ndarray) -> int:
    """The genus of a closed, connected, orientable triangle mesh: ``(2 - (V - E + F)) / 2``.

    Parameters
    ----------
    faces : (m, 3) int
        Triangles of a closed manifold surface (unreferenced vertices are not counted).
    """
    f = np.asarray(faces, dtype=np.int64)
    n_edges = len(_edge_table(f)[1])
    return (2 - (len(np.unique(f)) - n_edges + len(f))) // 2


def _check_genus(tm: trimesh.Trimesh, name: str) -> None:
    """Refuse a closed body with handles: the lacing closes one sheet into a sphere-like body only."""
    g = genus(tm.faces)
    if g == 0:
        return
    handles = "1 handle (a hole through it, as in a ring or a mug's handle)" if g == 1 else f"{g} handles (holes through it)"
    raise MeshError(
        f"The mesh '{name}' has genus {g}: it is closed but has {handles}. A pull-up object is one sheet "
        "laced shut around a sphere-like body (genus 0), and a sheet cannot close around a handle.",
        "Close the hole in a modelling tool (fill it, or cut the handle and cap both ends) so the body "
        "has genus 0, or make the part as separate genus-0 pieces.",
    )


def _repair(v: np.ndarray, f: np.ndarray, diag: float, params: MeshParams) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Safe repairs: keep the largest body; fill holes shorter than the limit; part sheets touching at a vertex."""
    fixes: list[str] = []
    bodies = _components(f)
    if bodies.max() > 0:
        tri = v[f]
        areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        body_area = np.bincount(bodies, weights=areas)
        keep = int(np.argmax(body_area))
        n_drop = int(bodies.max())
        f = f[bodies == keep]
        fixes.append(f"kept the largest of {n_drop + 1} bodies ({len(f)} faces), dropped {n_drop}")
    loops = _boundary_loops(f)
    limit = params.repair_max_hole_fraction * diag
    filled = 0
    new_v = [v]
    new_f = [f]
    nv = len(v)
    for lp in loops:
        length = float(np.linalg.norm(v[lp] - v[np.roll(lp, -1)], axis=1).sum())
        if length > limit or len(lp) < 3:
            continue
        if len(lp) == 3:
            new_f.append(np.array([[lp[0], lp[2], lp[1]]], np.int64))
        else:
            centre = v[lp].mean(axis=0, keepdims=True)
            new_v.append(centre)
            # The boundary loop runs with the faces' winding; the fill must run against it.
            fan = np.stack([np.roll(lp, -1), lp, np.full(len(lp), nv)], axis=1)
            new_f.append(fan)
            nv += 1
        filled += 1
    if filled:
        v = np.vstack(new_v)
        f = np.vstack(new_f)
        fixes.append(f"filled {filled} hole{'s' if filled != 1 else ''} shorter than {limit:.4g} units")
    v, f, parted = _split_bowties(v, f)
    if parted:
        fixes.append(f"parted the surface sheets touching at {parted} vertex{'es' if parted != 1 else ''} "
                     "(one copy of the vertex per sheet)")
    return f, v, fixes
