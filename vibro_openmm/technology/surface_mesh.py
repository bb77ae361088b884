"""The part's 3-D surface as a triangle mesh: the section maps lofted into ``.vtu`` and ``.ply``.

:func:`~vibro_openmm.technology.sections.surface_maps` samples each contour of the part (the outer
one and each hole) at n_u normalised arc lengths u in every section plane and between them, K rows
per contour (K = (sections - 1) n_between + 1, row k n_between in section k). :func:`surface_mesh`
takes that grid as it is: its vertices are the grid points (row-major per contour: vertex
``offset + i n_u + j`` is row i, sample j; contours one after another), and each grid quad
(i, j), (i, j + 1), (i + 1, j + 1), (i + 1, j) is split into the two triangles
(i, j), (i, j + 1), (i + 1, j + 1) and (i, j), (i + 1, j + 1), (i + 1, j). A closed contour wraps
in u (sample n_u - 1 joins sample 0: n_u quads per row gap), an open one does not (n_u - 1), so a
contour gives 2 (K - 1) n_u or 2 (K - 1) (n_u - 1) triangles. The surface is open at the first and
last section planes (no end caps) and is the ruled loft between the sections, also for a part
given as an STL: the mesh is never re-meshed from the STL.

Every mapped column is point data, in the results file's units (docs/results.md), and so are
``contour`` (the contour's index in the maps), ``section_index`` (k on section plane k, fractional
between planes: i / n_between) and ``arc_u`` (the normalised arc length u of the sample along the
contour, from the first section's start). :func:`write_surface` writes the mesh as VTK XML
unstructured grid (``.vtu``) and binary PLY (``.ply``, the columns as vertex properties) with
meshio, each file atomically (:func:`vibro_openmm.atomic.write_with`). Units: mm.
"""

from pathlib import Path

import numpy as np

from ..errors import UserError

#: Statistics columns of the segment table put on the surface (with every technology column).
STATISTICS_COLUMNS = ("rate_density", "mean_v_n", "energy_flux")
#: Point data that describes the grid, not a parameter.
GRID_FIELDS = ("contour", "section_index", "arc_u")


def surface_columns(segments):
    """The columns of a segment table (dict or Results.segments) a surface mesh carries:
    :data:`STATISTICS_COLUMNS` and every technology column
    (:data:`~vibro_openmm.technology.models.TECHNOLOGY_UNITS` but the ``problem`` bit flags,
    which do not interpolate) the table holds, in that order."""
    from .models import TECHNOLOGY_UNITS
    names = list(STATISTICS_COLUMNS) + [c for c in TECHNOLOGY_UNITS if c != "problem"]
    return [c for c in dict.fromkeys(names) if c in segments]


def triangle_count(n_u, rows, closed):
    """Triangles of one contour's loft: 2 (rows - 1) n_u when ``closed``, else
    2 (rows - 1) (n_u - 1)."""
    return 2 * (rows - 1) * (n_u if closed else n_u - 1)


def grid_triangles(rows, n_u, closed, offset=0):
    """Vertex indices (T, 3) of the triangles of a rows x n_u grid, vertex ``offset + i n_u + j``
    at row i, sample j; a ``closed`` grid wraps in j. See the module docstring for the split."""
    if rows < 2 or n_u < (3 if closed else 2):
        raise UserError(f"surface mesh: a grid of {rows} rows x {n_u} samples along a "
                        f"{'closed' if closed else 'open'} contour has no quad; it needs at least "
                        f"2 rows and {3 if closed else 2} samples")
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(n_u if closed else n_u - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    j1 = (j + 1) % n_u
    a, b = offset + i * n_u + j, offset + i * n_u + j1
    c, d = offset + (i + 1) * n_u + j1, offset + (i + 1) * n_u + j
    tri = np.empty((2 * a.size, 3), dtype=np.int32)      # PLY's widest integer
    tri[0::2] = np.column_stack([a, b, c])
    tri[1::2] = np.column_stack([a, c, d])
    return tri


def surface_mesh(maps, n_between, columns=None):
    """The triangulated surface of section maps, every column as point data.

    Parameters
    ----------
    maps : list of dict
        Per part contour, from :func:`~vibro_openmm.technology.sections.surface_maps`:
        ``points`` (K, n_u, 3) mm, ``closed`` and each column (K, n_u).
    n_between : int
        Rows between two consecutive section planes the maps were made with (``surface_rows``):
        row i lies in section plane i / n_between where that is whole.
    columns : list of str, optional
        Columns to carry (default: every array of the maps but ``points``, in the first map's
        order); each must be in every map.

    Returns
    -------
    meshio.Mesh
        Points (sum of K n_u, 3) mm, one ``triangle`` cell block, point data: each column in its
        stored unit (float64) and the grid fields ``contour`` (int32), ``section_index`` and
        ``arc_u`` (float64).

    Raises
    ------
    UserError
        No maps, a column missing from a map, or a grid too small for a quad.
    """
    import meshio
    if not maps:
        raise UserError("surface mesh: no contour maps given; it needs the maps of at least one "
                        "contour (surface_maps of two or more sections)")
    if columns is None:
        columns = [k for k in maps[0] if k not in ("points", "closed")]
    points, tris, fields = [], [], {c: [] for c in (*columns, *GRID_FIELDS)}
    offset = 0
    for k, m in enumerate(maps):
        rows, n_u = m["points"].shape[:2]
        closed = bool(m["closed"])
        points.append(np.asarray(m["points"], float).reshape(-1, 3))
        tris.append(grid_triangles(rows, n_u, closed, offset))
        for c in columns:
            if c not in m:
                raise UserError(f"surface mesh: column {c!r} is not in the map of contour {k}; "
                                f"give columns every contour's map holds")
            fields[c].append(np.asarray(m[c], float).reshape(-1))
        u = np.linspace(0.0, 1.0, n_u, endpoint=not closed)
        fields["contour"].append(np.full(rows * n_u, k, dtype=np.int32))
        fields["section_index"].append(np.repeat(np.arange(rows) / n_between, n_u))
        fields["arc_u"].append(np.tile(u, rows))
        offset += rows * n_u
    return meshio.Mesh(np.concatenate(points), [("triangle", np.concatenate(tris))],
                       point_data={c: np.concatenate(v) for c, v in fields.items()})


def write_surface(mesh, stem):
    """Write a surface mesh as ``STEM.vtu`` (VTK XML, binary, ParaView) and ``STEM.ply`` (binary
    little-endian PLY, every point-data array a vertex property), each atomically.

    Parameters
    ----------
    mesh : meshio.Mesh
        From :func:`surface_mesh`.
    stem : str or Path
        The path without suffix, e.g. ``OUT/part_surface``.

    Returns
    -------
    list of Path
        The ``.vtu`` and ``.ply`` written.
    """
    import meshio
    from ..atomic import write_with
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in ("vtu", "ply"):
        path = stem.with_name(f"{stem.name}.{fmt}")
        out.append(write_with(path, lambda tmp, fmt=fmt: meshio.write(str(tmp), mesh,
                                                                        file_format=fmt)))
    return out


def plot_column(mesh):
    """The column a 3-D view of the surface is coloured by: ``residual_stress``, else
    ``coverage``, else the first parameter of the mesh (None if it has none)."""
    names = [c for c in mesh.point_data if c not in GRID_FIELDS]
    for c in ("residual_stress", "coverage"):
        if c in names:
            return c
    return names[0] if names else None
