"""A software z-buffer rasteriser for triangle meshes in the OpenCV camera (numpy only).

Pipeline, one call each: ``rasterize`` (meshes in the camera frame + K -> which
triangle is nearest at every pixel), ``shade`` (smooth shading of those pixels)
and ``composite`` (alpha blending over a frame, optional edge antialiasing).

Conventions: vertices are camera-frame metres (x right, y down, z forward), K is
a 3x3 pinhole matrix, pixel ``(u, v)`` samples the point ``(u, v)`` (OpenCV's
integer pixel centres, the convention of ``geometry.project_points`` and cv2).

How it works. Triangles become a soup with per-corner positions and vertex
normals. Back faces (``(b - a) x (c - a)`` pointing away from the camera, for
meshes wound counter-clockwise seen from outside, as MANO and openhand are) are
dropped when culling; triangles crossing the near plane ``z = NEAR_PLANE_M`` are
clipped into one or two triangles, those behind it are dropped. Each triangle is
scan-converted exactly: per covered row, the span of pixel centres inside all
three edges is solved from the edge functions (the same float operations on a
shared edge from both sides, so neighbouring triangles leave no cracks), and
only those pixels become fragments, all triangles at once in numpy. Depth is
tested on 1/z, which is affine in screen space (perspective-correct), with
``np.maximum.at`` on one z-buffer shared by every mesh; only the window
around the meshes' projected bounding box is allocated. Shading interpolates
the vertex normals with perspective-correct barycentrics per pixel (Phong
interpolation), two-sided, with Lambert + ambient + Blinn-Phong specular from
one directional light.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
import torch

from handmotion.geometry.camera import check_intrinsics
from handmotion.geometry.checks import check_shape

#: Triangles are clipped against the plane z = NEAR_PLANE_M (metres) in front of the camera.
NEAR_PLANE_M = 1e-3
#: Upper bound on fragments generated at once (memory: ~40 bytes each).
CHUNK_FRAGMENTS = 1 << 20

ArrayLike = np.ndarray | torch.Tensor


@dataclass(frozen=True)
class Shading:
    """Lighting of the rendered meshes: one directional light in the camera frame.

    ``light_dir_cam`` points from the surface towards the light (default: from
    above-left, behind the camera). Colour = base * (ambient + diffuse * max(n.l, 0))
    + specular * max(n.h, 0) ** shininess (white highlight, Blinn-Phong).
    """

    ambient: float = 0.35
    diffuse: float = 0.7
    specular: float = 0.25
    shininess: float = 32.0
    light_dir_cam: tuple[float, float, float] = (-0.35, -0.5, -1.0)


@dataclass(frozen=True)
class Triangles:
    """Screen-space triangle soup of all meshes of a frame, N triangles.

    ``corners_cam (N, 3, 3)`` camera-frame corner positions, metres;
    ``normals_cam (N, 3, 3)`` corner vertex normals; ``mesh (N,)`` index of the
    mesh each triangle came from; ``bary_coef (N, 3, 3)``: row i holds (a, b, c)
    such that ``g_i(u, v) = a u + b v + c`` is corner i's screen barycentric over
    its depth, so ``1/z = sum_i g_i`` and ``g_i / sum_j g_j`` is the
    perspective-correct barycentric.
    """

    corners_cam: np.ndarray
    normals_cam: np.ndarray
    mesh: np.ndarray
    bary_coef: np.ndarray


@dataclass(frozen=True)
class Fragments:
    """Result of ``rasterize`` inside a pixel window of the image.

    ``window`` = (x0, y0, x1, y1): columns x0..x1-1 and rows y0..y1-1 of the
    ``image_size = (width, height)`` image (the meshes' bounding box plus a
    one-pixel margin, clipped to the image). ``triangle (h, w)`` int64 index into
    ``triangles`` of the nearest triangle, -1 where no mesh covers the pixel.
    """

    window: tuple[int, int, int, int]
    triangle: np.ndarray
    triangles: Triangles
    K: np.ndarray
    image_size: tuple[int, int]

    @property
    def covered(self) -> np.ndarray:
        """(h, w) bool: pixels covered by a mesh."""
        return self.triangle >= 0

    def interpolation(self, dtype: type = np.float64) -> tuple[np.ndarray, ...]:
        """Per covered pixel (row-major order, M of them): flat window index (M,),
        triangle (M,), pixel u (M,) and v (M,), and g (3, M) with g_i = barycentric_i / z_i
        (so depth = 1 / g.sum(0), perspective-correct barycentrics = g / g.sum(0))."""
        flat = np.flatnonzero(self.triangle >= 0)
        tri = self.triangle.reshape(-1)[flat]
        width = self.triangle.shape[1]
        u = (flat % width + self.window[0]).astype(dtype)
        v = (flat // width + self.window[1]).astype(dtype)
        coef = self.triangles.bary_coef.astype(dtype).transpose(1, 2, 0)  # (corner, a/b/c, N)
        g = np.stack([coef[i, 0][tri] * u + coef[i, 1][tri] * v + coef[i, 2][tri] for i in range(3)])
        return flat, tri, u, v, g

    def barycentrics(self) -> np.ndarray:
        """(M, 3) perspective-correct barycentrics of the covered pixels (row-major order)."""
        g = self.interpolation()[-1]
        return (g / g.sum(0)).T

    def depth_m(self) -> np.ndarray:
        """(h, w) camera-frame depth z of the nearest surface, metres; inf where uncovered."""
        flat, _, _, _, g = self.interpolation()
        depth = np.full(self.triangle.size, np.inf)
        depth[flat] = 1.0 / g.sum(0)
        return depth.reshape(self.triangle.shape)

    def mesh_index(self) -> np.ndarray:
        """(h, w) int64 index of the nearest mesh, -1 where uncovered."""
        out = np.full(self.triangle.shape, -1, dtype=np.int64)
        out[self.covered] = self.triangles.mesh[self.triangle[self.covered]]
        return out


def _as_numpy(x: ArrayLike, dtype: type) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


def vertex_normals(vertices: ArrayLike, faces: ArrayLike) -> np.ndarray:
    """Area-weighted unit vertex normals: vertices (V, 3), faces (F, 3) -> (V, 3).

    Outward for meshes wound counter-clockwise seen from outside; zero for
    vertices that no face uses.
    """
    v = _as_numpy(vertices, np.float64)
    f = _as_numpy(faces, np.int64)
    check_shape(v, ("V", 3), "vertices")
    check_shape(f, ("F", 3), "faces")
    corners = v[f]
    face_n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])  # length = 2 * area
    ids = f.reshape(-1)
    normals = np.stack(
        [np.bincount(ids, weights=np.repeat(face_n[:, c], 3), minlength=len(v)) for c in range(3)], axis=-1
    )
    length = np.linalg.norm(normals, axis=-1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)


def _clip_near(pos: np.ndarray, nrm: np.ndarray, mesh: np.ndarray, near: float) -> tuple[np.ndarray, ...]:
    """Clip triangles (N, 3, 3) against z >= near; winding and per-corner attributes kept."""
    inside = pos[..., 2] >= near
    count = inside.sum(1)
    keep = count == 3
    out = [(pos[keep], nrm[keep], mesh[keep])]
    for n_in in (1, 2):
        sel = np.nonzero(count == n_in)[0]
        if not len(sel):
            continue
        # roll each triangle so the lone vertex (inside for n_in=1, outside for 2) comes first
        lone = np.argmax(inside[sel] if n_in == 1 else ~inside[sel], axis=1)
        order = (lone[:, None] + np.arange(3)) % 3
        p = np.take_along_axis(pos[sel], order[..., None], 1)
        a = np.take_along_axis(nrm[sel], order[..., None], 1)

        def cut(i: int, j: int) -> tuple[np.ndarray, np.ndarray]:  # point on edge i->j at z = near
            t = ((near - p[:, i, 2]) / (p[:, j, 2] - p[:, i, 2]))[:, None]
            return p[:, i] + t * (p[:, j] - p[:, i]), a[:, i] + t * (a[:, j] - a[:, i])

        p01, a01 = cut(0, 1)
        p20, a20 = cut(2, 0)
        m = mesh[sel]
        if n_in == 1:  # corner 0 inside: (0, 0->1, 2->0)
            out.append((np.stack([p[:, 0], p01, p20], 1), np.stack([a[:, 0], a01, a20], 1), m))
        else:  # corner 0 outside: quad (0->1, 1, 2, 2->0) as two triangles
            out.append((np.stack([p01, p[:, 1], p[:, 2]], 1), np.stack([a01, a[:, 1], a[:, 2]], 1), m))
            out.append((np.stack([p01, p[:, 2], p20], 1), np.stack([a01, a[:, 2], a20], 1), m))
    return tuple(np.concatenate(parts) for parts in zip(*out))


def _triangle_soup(
    meshes: Sequence[tuple[ArrayLike, ArrayLike]], cull_backfaces: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos, nrm, mesh = [np.zeros((0, 3, 3))], [np.zeros((0, 3, 3))], [np.zeros(0, dtype=np.int64)]
    for i, (vertices, faces) in enumerate(meshes):
        v = _as_numpy(vertices, np.float64)
        f = _as_numpy(faces, np.int64)
        check_shape(v, ("V", 3), f"meshes[{i}] vertices")
        check_shape(f, ("F", 3), f"meshes[{i}] faces")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"meshes[{i}] faces: vertex ids must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]")
        if not np.isfinite(v).all():
            raise ValueError(f"meshes[{i}] vertices contain NaN or inf")
        corners = v[f]
        if cull_backfaces:
            face_n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
            front = np.einsum("fc,fc->f", face_n, corners[:, 0]) < 0
            f, corners = f[front], corners[front]
        pos.append(corners)
        nrm.append(vertex_normals(v, _as_numpy(faces, np.int64))[f])
        mesh.append(np.full(len(f), i, dtype=np.int64))
    return _clip_near(np.concatenate(pos), np.concatenate(nrm), np.concatenate(mesh), NEAR_PLANE_M)


def _project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``geometry.project_points`` in numpy for points in front of the near plane: (..., 3) -> (..., 2).

    The per-frame triangle soup is too small for torch's intra-op threads to pay off
    (and they stall under CPU contention); the test suite checks both agree.
    """
    x, y = points_cam[..., 0] / points_cam[..., 2], points_cam[..., 1] / points_cam[..., 2]
    return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)


def _setup(corners_px: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge functions of (N, 3, 2) screen triangles -> (edges (N, 3, 3), area2 (N,), bary_coef (N, 3, 3)).

    Edge i (opposite corner i, from corner i+1 to i+2): E_i(u, v) = A u + B v + C,
    equal to twice the signed area at corner i and zero on the edge.
    """
    x, y = corners_px[..., 0], corners_px[..., 1]
    xj, yj, xk, yk = np.roll(x, -1, 1), np.roll(y, -1, 1), np.roll(x, -2, 1), np.roll(y, -2, 1)
    edges = np.stack([yj - yk, xk - xj, xj * yk - xk * yj], axis=-1)  # (N, 3, 3)
    area2 = (edges[..., 2]).sum(1)  # E_0 + E_1 + E_2 at any point, here evaluated as the constant terms' sum
    bary_coef = edges / (area2[:, None, None] * depth[..., None])
    return edges, area2, bary_coef


def _max3(x: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(x[0], x[1]), x[2])


def _min3(x: np.ndarray) -> np.ndarray:
    return np.minimum(np.minimum(x[0], x[1]), x[2])


def _row_spans(edges: np.ndarray, tri: np.ndarray, rows: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray):
    """Integer column span [left, right] inside all three edges on each (triangle, row) pair.

    edges (3, 3, N): edge i's (A, B, C), oriented so that inside means E >= 0.
    """
    a = edges[:, 0][:, tri]  # (3, P)
    r = -(edges[:, 1][:, tri] * rows + edges[:, 2][:, tri])  # inside: a u >= r
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = r / a
    left = np.maximum(_max3(np.where(a > 0, np.ceil(bound), -np.inf)), x_lo)
    right = np.minimum(_min3(np.where(a < 0, np.floor(bound), np.inf)), x_hi)
    blocked = ((a == 0) & (r > 0)).any(axis=0)
    right[blocked] = x_lo[blocked] - 1
    return left.astype(np.int64), right.astype(np.int64)


def _scan(edges, inv_coef, box, first, window, zbuf, tbuf) -> None:
    """Rasterise one chunk of triangles (ids ``first`` onwards) into the window's buffers (max 1/z wins)."""
    x0, y0, x1, _ = window
    n_rows = box[:, 3] - box[:, 1] + 1
    tri = np.repeat(np.arange(len(box)), n_rows)
    rows = np.arange(len(tri)) - np.repeat(np.cumsum(n_rows) - n_rows - box[:, 1], n_rows)
    left, right = _row_spans(edges, tri, rows.astype(np.float64), box[tri, 0], box[tri, 2])
    count = np.maximum(right - left + 1, 0)
    total = int(count.sum())
    if total == 0:
        return
    # per row: 1/z and the pixel index at the span's left end, 1/z step per pixel
    slope = inv_coef[tri, 0]
    inv_z_left = slope * left + inv_coef[tri, 1] * rows + inv_coef[tri, 2]
    pix_left = (rows - y0) * (x1 - x0) + (left - x0)
    step = np.arange(total) - np.repeat(np.cumsum(count) - count, count)  # pixel offset within its row
    pix = np.repeat(pix_left, count) + step
    inv_z = np.repeat(inv_z_left, count) + np.repeat(slope, count) * step
    np.maximum.at(zbuf, pix, inv_z)
    win = inv_z >= zbuf[pix]
    tbuf[pix[win]] = np.repeat(tri + first, count)[win]


def rasterize(
    meshes: Sequence[tuple[ArrayLike, ArrayLike]],
    K: ArrayLike,
    image_size: tuple[int, int],
    cull_backfaces: bool = True,
) -> Fragments:
    """Z-buffer rasterisation of several meshes with one shared depth buffer.

    Args:
        meshes: list of (vertices_cam (V, 3) metres, faces (F, 3) vertex ids).
        K: (3, 3) intrinsics (OpenCV pinhole).
        image_size: (width, height) pixels.
        cull_backfaces: drop triangles facing away from the camera (needs
            consistent outward, counter-clockwise winding); False rasterises both
            sides (shading is two-sided either way).

    Returns:
        Fragments: nearest triangle per pixel in a window around the meshes.
    """
    K_np = _as_numpy(K, np.float64)
    check_intrinsics(torch.tensor(K_np))  # a copy: K may be a read-only array
    width, height = (int(s) for s in image_size)
    if width <= 0 or height <= 0:
        raise ValueError(f"image_size must be positive (width, height), got {image_size}")
    pos, nrm, mesh = _triangle_soup(meshes, cull_backfaces)
    corners_px = _project(pos, K_np)  # (N, 3, 2)
    edges, area2, bary_coef = _setup(corners_px, pos[..., 2])
    corners_t = corners_px.transpose(1, 0, 2)
    lo = np.maximum(np.ceil(_min3(corners_t)), 0)
    hi = np.minimum(np.floor(_max3(corners_t)), [width - 1, height - 1])
    keep = (area2 != 0) & (lo <= hi).all(1)
    triangles = Triangles(pos[keep], nrm[keep], mesh[keep], bary_coef[keep])
    # (3 edges, 3 coefficients, n), signed so that inside means E >= 0 for either winding
    edges = np.ascontiguousarray((edges[keep] * np.sign(area2[keep])[:, None, None]).transpose(1, 2, 0))
    box = np.concatenate([lo[keep], hi[keep]], axis=1).astype(np.int64)  # (n, 4): u0, v0, u1, v1
    if not len(box):
        return Fragments((0, 0, 0, 0), np.zeros((0, 0), np.int64), triangles, K_np, (width, height))
    window = (
        max(int(box[:, 0].min()) - 1, 0), max(int(box[:, 1].min()) - 1, 0),
        min(int(box[:, 2].max()) + 2, width), min(int(box[:, 3].max()) + 2, height),
    )
    h, w = window[3] - window[1], window[2] - window[0]
    zbuf = np.zeros(h * w)  # 1/z; 0 = infinitely far
    tbuf = np.full(h * w, -1, dtype=np.int64)
    inv_coef = triangles.bary_coef.sum(1)  # (n, 3): 1/z = a u + b v + c
    bound = np.cumsum((box[:, 2] - box[:, 0] + 1) * (box[:, 3] - box[:, 1] + 1))  # fragments at most
    start = 0
    while start < len(box):
        done = int(bound[start - 1]) if start else 0
        stop = max(int(np.searchsorted(bound, done + CHUNK_FRAGMENTS, side="right")), start + 1)
        sl = slice(start, stop)
        _scan(edges[..., sl], inv_coef[sl], box[sl], start, window, zbuf, tbuf)
        start = stop
    return Fragments(window, tbuf.reshape(h, w), triangles, K_np, (width, height))


def shade(fragments: Fragments, colors_rgb: ArrayLike, shading: Shading = Shading()) -> np.ndarray:
    """Smooth-shade the covered pixels: colours (n_meshes, 3) RGB in 0..255 ->
    (h, w, 3) float32 RGB in [0, 1] over the fragments' window (zero where uncovered).

    Normals are the vertex normals interpolated with perspective-correct
    barycentrics, renormalised and flipped towards the viewer (two-sided).
    Computed in float32 on the covered pixels only.
    """
    colors = _as_numpy(colors_rgb, np.float32).reshape(-1, 3) / 255.0
    n_meshes = int(fragments.triangles.mesh.max()) + 1 if len(fragments.triangles.mesh) else 0
    if len(colors) < n_meshes:
        raise ValueError(f"need one colour per mesh: got {len(colors)} colours for {n_meshes} meshes")
    out = np.zeros((*fragments.triangle.shape, 3), dtype=np.float32)
    flat, tri, u, v, g = fragments.interpolation(np.float32)
    if not len(flat):
        return out
    nrm = fragments.triangles.normals_cam.astype(np.float32).transpose(1, 2, 0)  # (corner, xyz, N)
    n = [sum(g[i] * nrm[i, c][tri] for i in range(3)) for c in range(3)]  # barycentric blend times 1/z > 0
    # unit ray from the camera through the pixel (K^-1 [u, v, 1]); to_eye = -ray
    K = fragments.K
    ry = (v - np.float32(K[1, 2])) / np.float32(K[1, 1])
    rx = (u - np.float32(K[0, 2]) - np.float32(K[0, 1]) * ry) / np.float32(K[0, 0])
    inv_ray = 1.0 / np.sqrt(rx * rx + ry * ry + 1.0)
    eye = (-rx * inv_ray, -ry * inv_ray, -inv_ray)
    n_dot_eye = n[0] * eye[0] + n[1] * eye[1] + n[2] * eye[2]
    # renormalise and face the viewer: scale by sign(n.eye) / |n|
    scale = np.copysign(1.0 / np.maximum(np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1e-12), n_dot_eye)
    n = [c * scale for c in n]
    light = np.asarray(shading.light_dir_cam, dtype=np.float32)
    light = light / np.linalg.norm(light)
    half = [light[c] + eye[c] for c in range(3)]
    half_dot_n = half[0] * n[0] + half[1] * n[1] + half[2] * n[2]
    half_len = np.sqrt(half[0] * half[0] + half[1] * half[1] + half[2] * half[2])
    cos_half = np.maximum(half_dot_n / np.maximum(half_len, 1e-12), 0.0)
    spec = np.float32(shading.specular) * cos_half ** np.float32(shading.shininess)
    lambert = np.maximum(n[0] * light[0] + n[1] * light[1] + n[2] * light[2], 0.0)
    intensity = np.float32(shading.ambient) + np.float32(shading.diffuse) * lambert
    base = colors[fragments.triangles.mesh[tri]]  # (M, 3)
    rgb = base * intensity[:, None] + spec[:, None]
    np.clip(rgb, 0.0, 1.0, out=rgb)
    out.reshape(-1, 3)[flat] = rgb
    return out


def scale_intrinsics(K: ArrayLike, scale_x: float, scale_y: float) -> np.ndarray:
    """(3, 3) intrinsics of the same camera on an image resampled by (scale_x, scale_y):
    pixel centres map as u' = (u + 0.5) * scale_x - 0.5 (and v likewise)."""
    K_np = _as_numpy(K, np.float64).copy()
    K_np[0] *= scale_x
    K_np[1] *= scale_y
    K_np[0, 2] += 0.5 * scale_x - 0.5
    K_np[1, 2] += 0.5 * scale_y - 0.5
    return K_np


def composite(
    image_rgb: np.ndarray, fragments: Fragments, shaded_rgb: np.ndarray, alpha: float = 0.7, antialias: bool = True
) -> np.ndarray:
    """Blend shaded pixels over (a copy of) an (H, W, 3) uint8 RGB image with opacity ``alpha``.

    ``antialias`` softens edges: the coverage and the colour premultiplied by it are
    filtered with a 3x3 binomial kernel, so silhouettes and occlusion edges get
    fractional coverage about one pixel wide while interiors keep their colour.

    Fragments rasterised at a lower resolution than the image (their ``image_size``
    smaller, with ``scale_intrinsics`` applied to K) are resampled to the image
    bilinearly: coverage and premultiplied colour, so edges stay soft.
    """
    if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8 RGB, got {image_rgb.shape} {image_rgb.dtype}")
    height, width = image_rgb.shape[:2]
    fw, fh = fragments.image_size
    if fw > width or fh > height:
        raise ValueError(f"image is {width}x{height} but the fragments were rasterised for the larger {fw}x{fh}")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1], got {alpha}")
    out = image_rgb.copy()
    x0, y0, x1, y1 = fragments.window
    if x1 <= x0 or y1 <= y0:
        return out
    coverage = (fragments.triangle >= 0).astype(np.float32)
    rgb = shaded_rgb  # zero where uncovered: colour premultiplied by coverage
    if antialias:
        kernel = np.array([0.25, 0.5, 0.25], dtype=np.float32)
        coverage = cv2.sepFilter2D(coverage, -1, kernel, kernel, borderType=cv2.BORDER_CONSTANT)
        rgb = cv2.sepFilter2D(shaded_rgb, -1, kernel, kernel, borderType=cv2.BORDER_CONSTANT)
    if (fw, fh) != (width, height):
        sx, sy = fw / width, fh / height
        X0, Y0 = max(math.floor((x0 + 0.5) / sx - 0.5) - 1, 0), max(math.floor((y0 + 0.5) / sy - 0.5) - 1, 0)
        X1, Y1 = min(math.ceil((x1 - 0.5) / sx - 0.5) + 2, width), min(math.ceil((y1 - 0.5) / sy - 0.5) + 2, height)
        # window pixel (i, j) of the image samples the fragments' window at (sx i + tx, sy j + ty)
        to_src = np.array([[sx, 0.0, (X0 + 0.5) * sx - 0.5 - x0], [0.0, sy, (Y0 + 0.5) * sy - 0.5 - y0]])
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        coverage = cv2.warpAffine(coverage, to_src, (X1 - X0, Y1 - Y0), flags=flags, borderMode=cv2.BORDER_CONSTANT)
        rgb = cv2.warpAffine(rgb, to_src, (X1 - X0, Y1 - Y0), flags=flags, borderMode=cv2.BORDER_CONSTANT)
        x0, y0, x1, y1 = X0, Y0, X1, Y1
    # out = frame (1 - alpha coverage) + alpha * premultiplied colour
    keep = 1.0 - np.float32(alpha) * coverage
    region = out[y0:y1, x0:x1].astype(np.float32)
    region *= keep[..., None]
    region += np.float32(255.0 * alpha) * rgb
    region += 0.5
    np.clip(region, 0.0, 255.0, out=region)
    out[y0:y1, x0:x1] = region.astype(np.uint8)
    return out
