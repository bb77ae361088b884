"""Sections of a 3-D part by a plane, from an STL (or any trimesh-readable) mesh.

The plane cuts the triangles into line segments (``trimesh.intersections.mesh_plane``); these are
chained into closed loops and expressed in 2-D plane coordinates (u, v). Loops nested an odd number
of times inside others are holes (free inside); the others are outer boundaries of the part (free
outside). A CAD export goes to section contours in one call::

    contours = section_stl("rib.stl", origin=(0, 0, 10), normal=(0, 0, 1))

Units: mm (the mesh's own unit times ``scale``).
"""

from pathlib import Path

import numpy as np
import trimesh
from matplotlib.path import Path as MplPath
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import UserError
from .contours import Contour


def plane_axes(normal, u_axis=None):
    """Orthonormal in-plane axes (u, v) of a plane with unit normal n, with u x v = n.

    Parameters
    ----------
    normal : array_like (3,)
    u_axis : array_like (3,), optional
        Direction projected onto the plane to give u; default the global axis least aligned with n.
    """
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    if u_axis is None:
        u_axis = np.eye(3)[np.argmin(np.abs(n))]
    u = np.asarray(u_axis, float)
    u = u - np.dot(u, n) * n
    if np.linalg.norm(u) < 1e-9:
        raise UserError(f"u_axis = {tuple(u_axis)} is normal to the plane; give a direction in it")
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def _chain(segments, tol):
    """Chain 2-D line segments (S, 2, 2) into closed loops of points."""
    ends = segments.reshape(-1, 2)
    pairs = cKDTree(ends).query_pairs(tol, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(ends), len(ends)))
    _, node = connected_components(graph, directed=False)  # end points within tol: one node
    a, b = node[0::2], node[1::2]
    keep = a != b
    a, b = a[keep], b[keep]
    adjacency = {}
    for k, (p, q) in enumerate(zip(a, b)):
        adjacency.setdefault(p, []).append(k)
        adjacency.setdefault(q, []).append(k)
    bad = [p for p, ks in adjacency.items() if len(ks) != 2]
    if bad:
        raise UserError("the section is not a set of closed loops (the mesh is not watertight, or "
                        "the plane runs along a face or edge); repair the mesh or shift the plane")
    used = np.zeros(len(a), dtype=bool)
    pos = {}
    for k in range(len(node)):
        pos.setdefault(node[k], ends[k])
    loops = []
    for start in range(len(a)):
        if used[start]:
            continue
        loop = [a[start]]
        cur, k = b[start], start
        used[k] = True
        while cur != loop[0]:
            loop.append(cur)
            k = next(e for e in adjacency[cur] if not used[e])
            used[k] = True
            cur = b[k] if a[k] == cur else a[k]
        loops.append(np.array([pos[p] for p in loop]))
    return loops


def _vector3(value, what):
    try:
        v = np.asarray(value, float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (3,) or not np.all(np.isfinite(v)):
        raise UserError(f"{what} = {value!r:.80}; give a 3-vector of finite numbers")
    return v


def section_mesh(mesh, origin, normal, u_axis=None, name="section"):
    """Contours of the section of a watertight mesh by a plane.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    origin : array_like (3,)
        A point of the plane, mm; it becomes (u, v) = (0, 0).
    normal : array_like (3,)
        Plane normal.
    u_axis : array_like (3,), optional
        See :func:`plane_axes`.
    name : str

    Returns
    -------
    list of Contour
        Outer loops free outside, holes free inside, in plane coordinates (u, v), mm.

    Raises
    ------
    UserError
        When the plane misses the mesh or the section is not made of closed loops.
    """
    origin, n = _vector3(origin, "plane origin_mm"), _vector3(normal, "plane normal")
    if u_axis is not None:
        _vector3(u_axis, "plane u_axis")
    if np.linalg.norm(n) == 0:
        raise UserError(f"plane normal = {normal!r}; give a non-zero 3-vector")
    n = n / np.linalg.norm(n)
    lines = trimesh.intersections.mesh_plane(mesh, n, origin)
    if len(lines) == 0:
        lo, hi = mesh.bounds
        d = (mesh.vertices - origin) @ n
        fmt = lambda x: "(" + ", ".join(f"{c:.4g}" for c in x) + ")"  # noqa: E731
        raise UserError(f"the plane through origin = {fmt(origin)} with normal = {fmt(n)} "
                        f"misses the mesh (bounds {fmt(lo)} to {fmt(hi)}; the mesh lies "
                        f"{d.min():.4g} to {d.max():.4g} mm from the plane along the normal); "
                        "move the plane origin into the part")
    u, v = plane_axes(n, u_axis)
    rel = lines - origin
    seg2 = np.stack([rel @ u, rel @ v], axis=-1)
    tol = 1e-9 * max(float(np.ptp(mesh.vertices, axis=0).max()), 1.0)
    loops = _chain(seg2, tol)
    depth = []
    for i, loop in enumerate(loops):
        inside = [MplPath(other).contains_point(loop[0]) for j, other in enumerate(loops) if j != i]
        depth.append(sum(inside))
    return [Contour(loop, True, "inside" if d % 2 else "outside",
                    f"{name} {'hole' if d % 2 else 'outer'} {k}")
            for k, (loop, d) in enumerate(zip(loops, depth))]


def section_stl(path, origin, normal, u_axis=None, scale=1.0, name=None):
    """Contours of the section of an STL (or other mesh file) by a plane; see :func:`section_mesh`.

    Parameters
    ----------
    path : str or Path
        Mesh file readable by trimesh.
    scale : float
        Factor from the file's unit to mm (1000 for metres).
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"mesh file {str(path)!r} " + ("is not a file" if path.exists() else
                        "does not exist") + "; give the path of an STL file")
    if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
        raise UserError(f"mesh file {str(path)!r}: scale = {scale!r}; give a finite factor > 0")
    try:
        mesh = trimesh.load_mesh(path)
    except Exception as exc:       # trimesh's parsers fail on bad bytes in many ways
        raise UserError(f"mesh file {str(path)!r} cannot be read as a mesh ({type(exc).__name__}: "
                        f"{str(exc)[:200]}); give an STL file") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or \
            not np.all(np.isfinite(mesh.vertices)):
        raise UserError(f"mesh file {str(path)!r} holds no usable triangle mesh (empty, not a "
                        "mesh, or with inf/nan vertices); give an STL file of the part")
    if scale != 1.0:
        mesh = mesh.copy()
        mesh.apply_scale(scale)
    return section_mesh(mesh, origin, normal, u_axis, name or str(path))
