"""Pure tensor geometry: rotations, camera projection, alignment, interpolation, shape checks."""

from handmotion.geometry.align import apply_similarity, rigid_align, similarity_align, umeyama
from handmotion.geometry.camera import (
    DEFAULT_HFOV_DEG,
    backproject_depth,
    check_intrinsics,
    default_intrinsics,
    project_points,
)
from handmotion.geometry.checks import check_shape
from handmotion.geometry.interpolate import (
    fill_gaps_axis_angle,
    fill_gaps_linear,
    gap_neighbours,
    resample_times,
    slerp_axis_angle,
)
from handmotion.geometry.rotations import (
    axis_angle_to_quat_xyzw,
    axis_angle_to_rot6d,
    axis_angle_to_rotmat,
    geodesic_distance,
    quat_xyzw_to_axis_angle,
    quat_xyzw_to_rotmat,
    rot6d_to_axis_angle,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_quat_xyzw,
    rotmat_to_rot6d,
)

__all__ = [name for name in dir() if not name.startswith("_")]
