"""Implicit-surface tools behind the openhand generator (numpy, float64, offline).

The openhand surface is a signed distance function (SDF) built from round cones (the
convex hull of two spheres) joined by smooth minimums; this module evaluates such
functions, extracts a closed triangle mesh from them (naive surface nets on a regular
grid), smooths the mesh and projects points onto a zero level set. Everything here is
deterministic and runs in well under a second at openhand's resolution.

Units are whatever the caller uses (the generator works in millimetres).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse

Sdf = Callable[[np.ndarray], np.ndarray]  # (N, 3) points -> (N,) signed distances


def round_cone_sdf(points: np.ndarray, a: np.ndarray, b: np.ndarray, r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Signed distance from points (N, 3) to P round cones -> (N, P).

    A round cone is the convex hull of the spheres (a, r_a) and (b, r_b); a, b (P, 3),
    r_a, r_b (P,) with ``|r_a - r_b| < |b - a|``. In the half-plane of the cone axis
    (u along the axis from a, v the distance from it) the tangent line of the two circles
    has unit normal ``(sin_t, cos_t)`` with ``sin_t = (r_a - r_b) / L``; points whose foot on
    that line falls between the tangent points are at ``u sin_t + v cos_t - r_a``, the others
    at their distance to the nearer sphere.
    """
    axis = b - a  # (P, 3)
    length = np.sqrt((axis**2).sum(-1))
    direction = axis / length[:, None]
    # Everything through (N, P) products: no (N, P, 3) intermediates.
    u = points @ direction.T - (a * direction).sum(-1)
    rel2 = (points**2).sum(-1)[:, None] - 2.0 * points @ a.T + (a**2).sum(-1)[None]
    v = np.sqrt(np.maximum(rel2 - u**2, 0.0))
    sin_t = (r_a - r_b) / length
    cos_t = np.sqrt(1.0 - sin_t**2)
    along = u * cos_t - v * sin_t  # coordinate along the tangent line, 0 at the first tangent point
    side = u * sin_t + v * cos_t - r_a
    cap_a = np.sqrt(u**2 + v**2) - r_a
    cap_b = np.sqrt((u - length) ** 2 + v**2) - r_b
    return np.where(along < 0.0, cap_a, np.where(along > length * cos_t, cap_b, side))


def smooth_min(d1: np.ndarray, d2: np.ndarray, k: float) -> np.ndarray:
    """Quadratic smooth minimum (union) of two distance fields with blend radius ``k``."""
    h = np.maximum(k - np.abs(d1 - d2), 0.0) / k
    return np.minimum(d1, d2) - h * h * k / 4.0


def smooth_union(columns: np.ndarray, k: float) -> np.ndarray:
    """Smooth union of the columns of (N, P) distances, left to right -> (N,)."""
    out = columns[:, 0]
    for p in range(1, columns.shape[1]):
        out = smooth_min(out, columns[:, p], k)
    return out


def sdf_gradient(sdf: Sdf, points: np.ndarray, eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Values (N,) and forward-difference gradients (N, 3) of an SDF at points (N, 3), one call."""
    stacked = np.concatenate([points] + [points + o for o in np.eye(3) * eps])
    values = sdf(stacked).reshape(4, len(points))
    return values[0], (values[1:] - values[0]).T / eps


def project_to_surface(sdf: Sdf, points: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Newton steps ``p -= f(p) grad f / |grad f|^2`` onto the zero level set -> (N, 3)."""
    p = points.copy()
    for _ in range(iterations):
        value, grad = sdf_gradient(sdf, p)
        p = p - (value / np.maximum((grad**2).sum(-1), 1e-12))[:, None] * grad
    return p


def surface_nets(sdf: Sdf, lo: np.ndarray, hi: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed triangle mesh of ``sdf < 0`` inside the box [lo, hi] (naive surface nets).

    One vertex per grid cell crossed by the surface (the mean of its edge crossings),
    one quad per crossed grid edge (split along its shorter diagonal), wound so that
    normals point toward positive distance (outward). The box must contain the whole
    surface with at least one cell of margin.

    Returns:
        vertices (V, 3) and faces (F, 3) int64.
    """
    counts = np.ceil((hi - lo) / spacing).astype(int) + 1
    axes = [lo[i] + spacing * np.arange(counts[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = sdf(grid.reshape(-1, 3)).reshape(tuple(counts))
    if (values[[0, -1]] < 0).any() or (values[:, [0, -1]] < 0).any() or (values[:, :, [0, -1]] < 0).any():
        raise ValueError("surface_nets: the surface reaches the grid boundary; enlarge the box")
    cell_shape = tuple(counts - 1)
    sums = np.zeros(cell_shape + (3,))
    hits = np.zeros(cell_shape)
    quads = []
    for axis in range(3):
        lo_sl = [slice(None)] * 3
        hi_sl = [slice(None)] * 3
        lo_sl[axis], hi_sl[axis] = slice(0, -1), slice(1, None)
        f0, f1 = values[tuple(lo_sl)], values[tuple(hi_sl)]
        crossed = (f0 < 0) != (f1 < 0)
        idx = np.argwhere(crossed)  # (E, 3) lower grid point of each crossed edge
        t = f0[crossed] / (f0[crossed] - f1[crossed])
        point = lo + spacing * idx
        point[:, axis] += spacing * t
        # The four cells around the edge, in counter-clockwise order about +axis.
        u, w = (axis + 1) % 3, (axis + 2) % 3
        ring = []
        for du, dw in ((-1, -1), (0, -1), (0, 0), (-1, 0)):
            cell = idx.copy()
            cell[:, u] += du
            cell[:, w] += dw
            ring.append(cell)
        for cell in ring:
            np.add.at(sums, tuple(cell.T), point)
            np.add.at(hits, tuple(cell.T), 1.0)
        inside_low = f0[crossed] < 0
        quad = np.stack([np.ravel_multi_index(tuple(c.T), cell_shape) for c in ring], axis=1)
        quad[~inside_low] = quad[~inside_low][:, ::-1]
        quads.append(quad)
    quads = np.concatenate(quads)
    active = np.flatnonzero(hits.reshape(-1) > 0)
    remap = np.full(hits.size, -1, dtype=np.int64)
    remap[active] = np.arange(active.size)
    vertices = sums.reshape(-1, 3)[active] / hits.reshape(-1)[active, None]
    quads = remap[quads]
    d02 = np.linalg.norm(vertices[quads[:, 0]] - vertices[quads[:, 2]], axis=-1)
    d13 = np.linalg.norm(vertices[quads[:, 1]] - vertices[quads[:, 3]], axis=-1)
    split02 = d02 <= d13
    faces = np.where(
        split02[:, None, None],
        np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1),
        np.stack([quads[:, [1, 2, 3]], quads[:, [1, 3, 0]]], axis=1),
    ).reshape(-1, 3)
    return vertices, faces.astype(np.int64)


def vertex_adjacency(faces: np.ndarray, num_vertices: int) -> scipy.sparse.csr_matrix:
    """Row-normalised vertex adjacency (V, V) of a triangle mesh (the umbrella operator)."""
    i = faces[:, [0, 1, 2, 1, 2, 0]].reshape(-1)
    j = faces[:, [1, 2, 0, 0, 1, 2]].reshape(-1)
    adj = scipy.sparse.coo_matrix((np.ones(i.size), (i, j)), shape=(num_vertices, num_vertices)).tocsr()
    adj.data[:] = 1.0
    degree = np.asarray(adj.sum(axis=1)).reshape(-1)
    return scipy.sparse.diags(1.0 / degree) @ adj


def smooth_on_surface(
    sdf: Sdf, vertices: np.ndarray, faces: np.ndarray, rounds: int = 4, steps: int = 4
) -> np.ndarray:
    """Taubin smoothing (lambda 0.5, mu -0.53) alternated with projection onto ``sdf = 0``.

    Evens out the staircase of the grid while keeping the vertices on the surface.
    """
    umbrella = vertex_adjacency(faces, len(vertices))
    v = vertices.copy()
    for _ in range(rounds):
        for _ in range(steps):
            v = v + 0.5 * (umbrella @ v - v)
            v = v - 0.53 * (umbrella @ v - v)
        v = project_to_surface(sdf, v)
    return v


def edge_face_counts(faces: np.ndarray) -> np.ndarray:
    """Number of faces on each undirected edge of a triangle mesh -> (E,) counts."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return counts


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unnormalised face normals (F, 3) (right-hand rule on the vertex order, twice the area)."""
    tri = vertices[faces]
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
