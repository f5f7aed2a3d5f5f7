"""The software rasteriser: coverage, perspective-correct depth, z-buffer, culling,
near-plane clipping, shading and compositing, on hand-made triangles and the openhand mesh."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from handmotion.geometry.camera import default_intrinsics, project_points
from handmotion.hand import load_hand_model
from handmotion.render.raster import NEAR_PLANE_M, Shading, composite, rasterize, shade, vertex_normals

W, H = 96, 72
K = default_intrinsics(W, H).numpy()
TRI = np.array([[0, 1, 2]])


def unproject(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(M,) pixels -> (M, 3) rays with z = 1."""
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=np.float64)], -1)


def plane_depth(corners: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Depth where each pixel's ray meets the triangle's plane."""
    n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    return (n @ corners[0]) / (unproject(u, v) @ n)


def pixels_inside(corners: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) masks of pixel centres inside / outside the projected convex polygon by more than ``margin`` px."""
    px = project_points(torch.from_numpy(corners), torch.from_numpy(K)).numpy()
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    dist = []
    for i in range(len(px)):
        a, b = px[i], px[(i + 1) % len(px)]
        dist.append(((b[0] - a[0]) * (vv - a[1]) - (b[1] - a[1]) * (uu - a[0])) / np.hypot(*(b - a)))
    dist = np.stack(dist) * np.sign(np.sum([np.cross(px[i], px[(i + 1) % len(px)]) for i in range(len(px))]))
    return (dist > margin).all(0), (dist < -margin).any(0)


def full_mask(fragments) -> np.ndarray:
    mask = np.zeros((H, W), dtype=bool)
    x0, y0, x1, y1 = fragments.window
    mask[y0:y1, x0:x1] = fragments.covered
    return mask


def full_depth(fragments) -> np.ndarray:
    depth = np.full((H, W), np.inf)
    x0, y0, x1, y1 = fragments.window
    depth[y0:y1, x0:x1] = fragments.depth_m()
    return depth


# a tilted triangle facing the camera (counter-clockwise seen from the camera side)
TILTED = np.array([[-0.10, -0.06, 0.40], [-0.02, 0.08, 0.55], [0.09, -0.05, 0.70]])


def facing(corners: np.ndarray) -> np.ndarray:
    """The same triangle wound to face the camera."""
    n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    return corners if n @ corners[0] < 0 else corners[[0, 2, 1]]


def test_coverage_matches_the_projected_triangle_and_depth_is_perspective_correct():
    corners = facing(TILTED)
    frags = rasterize([(corners, TRI)], K, (W, H))
    mask = full_mask(frags)
    inside, outside = pixels_inside(corners, 1e-6)
    assert inside.sum() > 300
    assert mask[inside].all() and not mask[outside].any()
    vv, uu = np.nonzero(mask)
    depth = full_depth(frags)[vv, uu]
    np.testing.assert_allclose(depth, plane_depth(corners, uu.astype(float), vv.astype(float)), rtol=1e-9)
    # screen-linear interpolation of depth would be off by millimetres on this tilt
    bary = frags.barycentrics()
    np.testing.assert_allclose(bary.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(bary @ corners, unproject(uu, vv) * depth[:, None], atol=1e-12)


def test_shared_edge_leaves_no_cracks_and_z_buffer_keeps_the_nearest():
    # a square at z = 0.5 whose corners (and so its diagonal's pixel centres) fall on pixel centres
    corners_px = np.array([[20.0, 10.0], [70.0, 10.0], [70.0, 60.0], [20.0, 60.0]])
    quad = np.concatenate([(corners_px - K[:2, 2]) / K[[0, 1], [0, 1]] * 0.5, np.full((4, 1), 0.5)], 1)
    faces = np.array([[0, 2, 1], [0, 3, 2]])
    frags = rasterize([(quad, faces)], K, (W, H))
    mask = full_mask(frags)
    inside, outside = pixels_inside(quad, 1e-6)
    assert mask[inside].all() and not mask[outside].any()
    diagonal = (np.arange(21, 70), np.arange(11, 60))
    assert mask[diagonal[1], diagonal[0]].all()
    # a nearer and a farther square over each other, in both orders
    near_sq = quad * np.array([0.5, 0.5, 0.0]) + np.array([0, 0, 0.45])
    far_sq = quad * np.array([1.0, 1.0, 0.0]) + np.array([0, 0, 0.8])
    for meshes, near_index in (([(near_sq, faces), (far_sq, faces)], 0), ([(far_sq, faces), (near_sq, faces)], 1)):
        frags = rasterize(meshes, K, (W, H))
        x0, y0, _, _ = frags.window
        mesh = frags.mesh_index()
        assert mesh[H // 2 - y0, W // 2 - x0] == near_index
        assert set(np.unique(mesh)) == {-1, 0, 1}
        np.testing.assert_allclose(frags.depth_m()[H // 2 - y0, W // 2 - x0], 0.45)


def test_back_faces_are_culled_only_when_asked():
    back = facing(TILTED)[[0, 2, 1]]
    assert not rasterize([(back, TRI)], K, (W, H)).covered.any()
    both = rasterize([(back, TRI)], K, (W, H), cull_backfaces=False)
    front = rasterize([(back[[0, 2, 1]], TRI)], K, (W, H))
    np.testing.assert_array_equal(full_mask(both), full_mask(front))


def test_triangles_crossing_the_near_plane_are_clipped():
    # one corner behind the camera: only the part in front is drawn, at the right depth
    corners = facing(np.array([[-0.05, -0.04, 0.3], [0.06, -0.03, 0.35], [0.0, 0.05, -0.2]]))
    frags = rasterize([(corners, TRI)], K, (W, H))
    vv, uu = np.nonzero(full_mask(frags))
    assert len(vv) > 100
    depth = full_depth(frags)[vv, uu]
    assert (depth >= NEAR_PLANE_M - 1e-12).all()
    np.testing.assert_allclose(depth, plane_depth(corners, uu.astype(float), vv.astype(float)), rtol=1e-9)
    # two corners behind: still the visible part only
    corners2 = facing(np.array([[0.0, 0.0, 0.3], [0.3, -0.2, -0.1], [-0.3, -0.1, -0.2]]))
    frags2 = rasterize([(corners2, TRI)], K, (W, H))
    vv, uu = np.nonzero(full_mask(frags2))
    assert len(vv) > 50
    np.testing.assert_allclose(full_depth(frags2)[vv, uu], plane_depth(corners2, uu.astype(float), vv.astype(float)),
                               rtol=1e-9)
    # entirely behind the camera: nothing
    assert not rasterize([(corners - np.array([0.0, 0.0, 1.0]), TRI)], K, (W, H), cull_backfaces=False).covered.any()


def icosphere(radius: float, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A subdivided octahedron projected onto a sphere (outward counter-clockwise faces)."""
    v = [np.array(p, dtype=float) for p in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))]
    faces = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    for _ in range(3):
        cache: dict = {}

        def mid(a: int, b: int) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                v.append((v[a] + v[b]) / np.linalg.norm(v[a] + v[b]))
                cache[key] = len(v) - 1
            return cache[key]

        faces = [f for a, b, c in faces for f in
                 ((a, mid(a, b), mid(c, a)), (b, mid(b, c), mid(a, b)), (c, mid(c, a), mid(b, c)), (mid(a, b), mid(b, c), mid(c, a)))]
    verts = np.array(v) * radius + centre
    return verts, np.array(faces)


def test_vertex_normals_of_a_sphere_point_outward():
    verts, faces = icosphere(0.05, np.array([0.0, 0.0, 0.5]))
    n = vertex_normals(verts, faces)
    radial = (verts - [0.0, 0.0, 0.5]) / 0.05
    assert (np.einsum("vc,vc->v", n, radial) > 0.99).all()


def test_sphere_shading_follows_the_light():
    verts, faces = icosphere(0.05, np.array([0.0, 0.0, 0.5]))
    frags = rasterize([(verts, faces)], K, (W, H))
    light_left = Shading(specular=0.0, light_dir_cam=(-1.0, 0.0, -0.3))
    rgb = shade(frags, [(200, 200, 200)], light_left)
    x0, y0, _, _ = frags.window
    row = H // 2 - y0
    cols = np.nonzero(frags.covered[row])[0]
    left_px, right_px = rgb[row, cols[len(cols) // 6]], rgb[row, cols[-len(cols) // 6]]
    assert left_px.mean() > right_px.mean() + 0.2
    # the dark side gets the ambient term only
    np.testing.assert_allclose(right_px, 200 / 255 * light_left.ambient, atol=1e-5)
    # specular highlight: the brightest pixel is near where the half vector meets the sphere
    rgb = shade(frags, [(100, 100, 100)], Shading(light_dir_cam=(0.0, 0.0, -1.0)))
    brightest = np.unravel_index(np.argmax(rgb.sum(-1)), rgb.shape[:2])
    assert abs(brightest[0] + y0 - H / 2) <= 2 and abs(brightest[1] + x0 - W / 2) <= 2


def test_shading_is_two_sided():
    corners = facing(TILTED)
    front = shade(rasterize([(corners, TRI)], K, (W, H)), [(90, 160, 220)])
    back = shade(rasterize([(corners[[0, 2, 1]], TRI)], K, (W, H), cull_backfaces=False), [(90, 160, 220)])
    np.testing.assert_allclose(front, back, atol=1e-6)


def test_composite_blends_only_covered_pixels():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    frags = rasterize([(facing(TILTED), TRI)], K, (W, H))
    rgb = shade(frags, [(255, 0, 0)])
    mask = full_mask(frags)
    np.testing.assert_array_equal(composite(image, frags, rgb, alpha=0.0), image)
    opaque = composite(image, frags, rgb, alpha=1.0, antialias=False)
    x0, y0, x1, y1 = frags.window
    np.testing.assert_array_equal(opaque[~mask], image[~mask])
    np.testing.assert_allclose(opaque[y0:y1, x0:x1][frags.covered], np.round(255 * rgb[frags.covered]), atol=1)
    half = composite(image, frags, rgb, alpha=0.5, antialias=False).astype(float)
    expected = 0.5 * image[mask] + 0.5 * np.round(255 * rgb[frags.covered])
    np.testing.assert_allclose(half[mask], expected, atol=1.01)
    # antialiasing: fractional coverage only within a pixel of the silhouette
    soft = composite(image, frags, rgb, alpha=1.0, antialias=True)
    changed = (soft != image).any(-1)
    inside, outside = pixels_inside(facing(TILTED), 1.5)
    assert not changed[outside].any() and changed[inside].all()


def test_openhand_silhouette_contains_its_projected_vertices():
    model = load_hand_model("openhand")
    orient = torch.tensor([[1.2092, 1.2092, 1.2092]])  # fingers up, palm to the camera
    pose = torch.zeros(1, 15, 3)
    pose[0, :12, 2] = 0.4
    verts = model(orient, pose, transl=torch.tensor([[0.0, 0.05, 0.5]])).vertices[0].double()
    k = default_intrinsics(320, 240)
    frags = rasterize([(verts, model.faces)], k, (320, 240))
    px = project_points(verts, k).numpy()
    x0, y0, x1, y1 = frags.window
    assert x0 <= px[:, 0].min() and px[:, 0].max() < x1 and y0 <= px[:, 1].min() and px[:, 1].max() < y1
    cols, rows = np.round(px).astype(int).T - np.array([[x0], [y0]])
    near_mask = cv2.dilate(frags.covered.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert near_mask[rows, cols].all()  # every vertex on or within a pixel of the silhouette
    # no holes: every uncovered pixel connects to the window's (uncovered) border
    _, labels = cv2.connectedComponents((~frags.covered).astype(np.uint8), connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    assert np.isin(labels[~frags.covered], border).all()
    depth = frags.depth_m()[frags.covered]
    z = verts[:, 2].numpy()
    assert z.min() - 1e-3 <= depth.min() and depth.max() <= z.max() + 1e-3


def test_empty_and_invalid_inputs():
    image = np.zeros((H, W, 3), np.uint8)
    frags = rasterize([], K, (W, H))
    assert frags.triangle.size == 0
    np.testing.assert_array_equal(composite(image, frags, shade(frags, np.zeros((0, 3)))), image)
    with pytest.raises(ValueError, match="pinhole"):
        rasterize([(TILTED, TRI)], np.eye(3) * np.array([1, 1, 0]), (W, H))
    with pytest.raises(ValueError, match="vertex ids"):
        rasterize([(TILTED, np.array([[0, 1, 3]]))], K, (W, H))
    with pytest.raises(ValueError, match="colour"):
        shade(rasterize([(facing(TILTED), TRI)], K, (W, H)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="rasterised for"):
        composite(np.zeros((10, 10, 3), np.uint8), frags, shade(frags, np.zeros((0, 3))))


def test_numpy_projection_matches_geometry_project_points():
    from handmotion.render.raster import _project

    rng = np.random.default_rng(3)
    points = rng.uniform([-0.2, -0.2, 0.1], [0.2, 0.2, 1.0], (50, 3, 3))
    k = K.copy()
    k[0, 1] = 0.7  # with skew
    np.testing.assert_allclose(_project(points, k), project_points(torch.from_numpy(points), torch.from_numpy(k)).numpy(),
                               rtol=1e-12)
