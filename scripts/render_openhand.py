"""Render the openhand model in a few poses to PNG (matplotlib, flat Lambert shading).

Usage: python scripts/render_openhand.py [OUT_DIR]   (default /tmp/openhand_renders)
Poses are set as anatomical angles (handmotion.hand.anatomy) and skinned by the hand layer.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from handmotion.hand import load_hand_model  # noqa: E402
from handmotion.hand.anatomy import FINGER_ROWS, anatomical_to_axis_angle, joint_axes  # noqa: E402


def _deg(rows: dict[str, list[tuple[float, float, float]]]) -> torch.Tensor:
    angles = torch.zeros(15, 3, dtype=torch.float64)
    for finger, joints in rows.items():
        for row, values in zip(FINGER_ROWS[finger], joints):
            angles[row] = torch.deg2rad(torch.tensor(values, dtype=torch.float64))
    return angles


_CURL = [(85, 0, 0), (95, 0, 0), (60, 0, 0)]
POSES = {
    "rest": _deg({}),
    "fist": _deg({"index": _CURL, "middle": _CURL, "ring": _CURL, "pinky": _CURL,
                  "thumb": [(50, 5, 0), (45, 0, 0), (40, 0, 0)]}),
    "pinch": _deg({"index": [(45, 0, 0), (45, 0, 0), (25, 0, 0)], "middle": [(30, 0, 0), (35, 0, 0), (20, 0, 0)],
                   "ring": [(30, 0, 0), (35, 0, 0), (20, 0, 0)], "pinky": [(30, 0, 0), (35, 0, 0), (20, 0, 0)],
                   "thumb": [(30, 10, 0), (15, 0, 0), (0, 0, 0)]}),
    "point": _deg({"middle": _CURL, "ring": _CURL, "pinky": _CURL, "thumb": [(40, 25, 0), (35, 0, 0), (30, 0, 0)]}),
}
# Views of the display frame (x, -z, y): the back of the hand (+y) is "up" (elev, azim degrees).
VIEWS = {"dorsal": (90, -90), "palmar": (-90, -90), "radial side": (10, -80), "oblique": (35, -130)}
_TO_DISPLAY = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # a proper rotation


def render(vertices: np.ndarray, faces: np.ndarray, joints: np.ndarray, path: Path, title: str) -> None:
    fig = plt.figure(figsize=(16, 4.5))
    vertices, joints = vertices @ _TO_DISPLAY.T, joints @ _TO_DISPLAY.T
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
    centre = vertices.mean(0)
    half = (vertices.max(0) - vertices.min(0)).max() / 2
    for i, (name, (elev, azim)) in enumerate(VIEWS.items()):
        ax = fig.add_subplot(1, len(VIEWS), i + 1, projection="3d")
        ax.set_proj_type("ortho")
        e, a = np.deg2rad(elev), np.deg2rad(azim)
        eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        shade = 0.25 + 0.75 * np.clip(normals @ eye, 0, 1)
        colors = np.clip(np.array([0.93, 0.75, 0.62])[None] * shade[:, None], 0, 1)
        ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolors=colors, linewidths=0.2))
        ax.scatter(*joints.T, c="b", s=6, depthshade=False)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        ax.set_title(f"{title} ({name})")
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.92, wspace=0)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/openhand_renders")
    out.mkdir(parents=True, exist_ok=True)
    model = load_hand_model("openhand").to(torch.float64)
    betas = torch.zeros(model.num_betas, dtype=torch.float64)
    axes = joint_axes(model.rest_joints(betas))
    faces = model.faces.numpy()
    for name, angles in POSES.items():
        pose = anatomical_to_axis_angle(angles, axes)
        output = model(torch.zeros(3, dtype=torch.float64), pose, betas)
        render(output.vertices.numpy(), faces, output.joints.numpy(), out / f"{name}.png", name)
    for k in (0, 1):
        for sign in (-2, 2):
            b = betas.clone()
            b[k] = sign
            output = model(torch.zeros(3, dtype=torch.float64), torch.zeros(15, 3, dtype=torch.float64), b)
            render(output.vertices.numpy(), faces, output.joints.numpy(), out / f"beta{k}_{sign:+d}.png", f"beta{k}={sign:+d}")


if __name__ == "__main__":
    main()
