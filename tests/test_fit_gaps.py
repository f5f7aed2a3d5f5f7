"""The root over frames without evidence, solved exactly (fit/gaps.py), against the loss
terms it minimises and against analytic cases."""

from __future__ import annotations

import numpy as np
import torch

from handmotion.fit import gaps, losses


def _rate(T: int, seed: int = 0) -> torch.Tensor:
    """(T-1,) uneven frame rates around 30 fps (1/s)."""
    rng = np.random.default_rng(seed)
    return torch.as_tensor(1.0 / (rng.uniform(0.8, 1.2, T - 1) / 30.0))


def _terms(path: torch.Tensor, rate: torch.Tensor, wv: float, wa: float) -> torch.Tensor:
    return wv * losses.translation_smoothness_loss(path, rate) + wa * losses.translation_acceleration_loss(path, rate)


def test_smoothness_matrix_is_the_loss_terms():
    """x^T Q x / 2 equals the weighted velocity and acceleration terms of fit/losses.py."""
    T, rate = 17, _rate(17)
    x = torch.randn(T, 3, dtype=torch.float64)
    q = gaps.smoothness_matrix(rate, 5.0, 0.1)
    quadratic = 0.5 * float((x * (q @ x)).sum())
    assert np.isclose(quadratic, float(_terms(x, rate, 5.0, 0.1)), rtol=1e-10)


def test_solved_frames_are_the_minimiser_and_the_others_stay():
    """The gradient of the terms vanishes on the solved frames; the fixed frames are unchanged."""
    T, rate = 40, _rate(40, 1)
    x = torch.randn(T, 3, dtype=torch.float64)
    free = torch.zeros(T, dtype=torch.bool)
    free[:3] = free[12:25] = free[37:] = True  # a gap at each end and one inside
    out = gaps.solve_path(x, free, rate, 5.0, 0.1).requires_grad_(True)
    _terms(out, rate, 5.0, 0.1).backward()
    assert out.grad[free].abs().max() < 1e-9 * out.grad[~free].abs().max()
    assert torch.equal(out.detach()[~free], x[~free])


def test_runs_one_frame_apart_are_solved_together():
    """Two runs of free frames with one fixed frame between them share acceleration terms;
    the gradient still vanishes on both."""
    T, rate = 30, _rate(30, 4)
    x = torch.randn(T, 3, dtype=torch.float64)
    free = torch.zeros(T, dtype=torch.bool)
    free[5:10] = free[11:16] = True
    out = gaps.solve_path(x, free, rate, 5.0, 0.1).requires_grad_(True)
    _terms(out, rate, 5.0, 0.1).backward()
    assert out.grad[free].abs().max() < 1e-9 * out.grad[~free].abs().max()


def test_velocity_alone_gives_the_straight_line():
    """With the velocity term alone the minimiser is the straight line between the frames
    either side, its steps in proportion to the squared time steps (the term is a mean of
    squared per-step velocities: on even frames, linear in time), held past the last frame."""
    T, rate = 20, _rate(20, 2)
    x = torch.randn(T, 3, dtype=torch.float64)
    free = torch.zeros(T, dtype=torch.bool)
    free[5:11] = free[16:] = True
    out = gaps.solve_path(x, free, rate, 1.0, 0.0)
    dt2 = (1.0 / rate[4:11]) ** 2
    a = (torch.cumsum(dt2, 0)[:-1] / dt2.sum())[:, None]
    assert torch.allclose(out[5:11], (1 - a) * x[4] + a * x[11], atol=1e-10)
    assert torch.allclose(out[16:], x[15].expand(4, 3), atol=1e-10)
    even = torch.full((T - 1,), 30.0, dtype=torch.float64)
    a = (torch.arange(1, 7, dtype=torch.float64) / 7)[:, None]
    assert torch.allclose(gaps.solve_path(x, free, even, 1.0, 0.0)[5:11], (1 - a) * x[4] + a * x[11], atol=1e-10)


def test_solved_orientation_minimises_its_smoothness_term():
    """The solved orientations give a lower rotation smoothness term than SLERP in time and
    than small random turns of them; the frames with evidence are unchanged."""
    from handmotion.geometry.interpolate import fill_gaps_axis_angle
    from handmotion.geometry.rotations import axis_angle_to_rotmat

    T, rate = 24, _rate(24, 3)
    gen = torch.Generator().manual_seed(0)
    aa = torch.randn(T, 3, generator=gen, dtype=torch.float64)
    free = torch.zeros(T, dtype=torch.bool)
    free[6:15] = free[20:] = True
    solved = gaps.solve_orientation(aa, free, rate)
    assert torch.equal(solved[~free], aa[~free])

    def term(r):
        return float(losses.rotation_smoothness_loss(axis_angle_to_rotmat(r), rate))

    best = term(solved)
    times = torch.cat([torch.zeros(1, dtype=torch.float64), torch.cumsum(1.0 / rate, 0)])
    assert best < term(fill_gaps_axis_angle(aa, ~free, times))
    for _ in range(20):
        turn = torch.where(free[:, None], 1e-3 * torch.randn(T, 3, generator=gen, dtype=torch.float64), 0.0)
        moved = (axis_angle_to_rotmat(turn) @ axis_angle_to_rotmat(solved))
        assert best <= float(losses.rotation_smoothness_loss(moved, rate)) + 1e-12


def test_nothing_to_solve_leaves_the_path():
    x = torch.randn(10, 3, dtype=torch.float64)
    rate = _rate(10)
    for free in (torch.zeros(10, dtype=torch.bool), torch.ones(10, dtype=torch.bool)):
        assert torch.equal(gaps.solve_path(x, free, rate, 5.0, 0.1), x)
    end = torch.zeros(10, dtype=torch.bool)
    end[-4:] = True
    assert torch.equal(gaps.solve_path(x, end, rate, 0.0, 0.0), x)  # no term: no unique minimiser


def _free_frames(T: int, *runs: tuple[int, int]) -> torch.Tensor:
    free = torch.zeros(T, dtype=torch.bool)
    for a, b in runs:
        free[a:b] = True
    return free


def test_solve_rotations_without_acceleration_is_slerp():
    """Acceleration weight 0 is ``solve_orientation`` exactly; a vanishing one tends to it
    (about the anchor, SLERP is the straight line the velocity term alone gives)."""
    T, rate = 30, _rate(30, 5)
    gen = torch.Generator().manual_seed(1)
    aa = 0.8 * torch.randn(T, 3, generator=gen, dtype=torch.float64)
    free = _free_frames(T, (0, 3), (8, 16), (24, 30))
    assert torch.equal(gaps.solve_rotations(aa, free, rate, 1.0, 0.0), gaps.solve_orientation(aa, free, rate))
    tiny = gaps.solve_rotations(aa, free, rate, 1.0, 1e-12)
    assert torch.allclose(tiny, gaps.solve_orientation(aa, free, rate), atol=1e-8)


def test_solve_rotations_about_one_axis_is_the_linear_solve_of_the_angle():
    """About a fixed axis the rotation vectors are exact coordinates, so the solve is
    ``solve_path`` of the angle (uneven steps; gaps at the start, inside and at the end)."""
    T, rate = 36, _rate(36, 6)
    axis = torch.tensor([0.3, -0.5, 0.8], dtype=torch.float64)
    axis = axis / axis.norm()
    times = torch.cat([torch.zeros(1, dtype=torch.float64), torch.cumsum(1.0 / rate, 0)])
    angle = 1.5 * torch.sin(2.5 * times)  # rad, within (-pi, pi)
    free = _free_frames(T, (0, 4), (9, 21), (31, 36))
    solved = gaps.solve_rotations(angle[:, None] * axis, free, rate, 1.0, 0.3)
    expected = gaps.solve_path(angle[:, None], free, rate, 1.0, 0.3)
    assert torch.allclose(solved, expected * axis, atol=1e-10)
    assert not torch.allclose(solved, gaps.solve_orientation(angle[:, None] * axis, free, rate), atol=1e-3)


def test_solve_rotations_carries_angular_velocity_into_a_gap():
    """A joint accelerating about a tilted axis (theta = 2 t^2): over a 0.5 s gap an
    acceleration weight keeps the turn's rate from the frames either side; SLERP turns
    at the gap's average rate. Per joint of a (T, J, 3) pose, frames with evidence unchanged."""
    from handmotion.geometry.rotations import axis_angle_to_rotmat, geodesic_distance

    T = 40
    t = torch.arange(T, dtype=torch.float64) / 30.0
    rate = torch.full((T - 1,), 30.0, dtype=torch.float64)
    axes = torch.nn.functional.normalize(torch.tensor([[0.3, -0.5, 0.8], [1.0, 0.2, 0.0]], dtype=torch.float64), dim=-1)
    pose = (2.0 * t**2)[:, None, None] * axes  # (T, 2, 3)
    free = _free_frames(T, (12, 27))

    def worst(r):
        return float(geodesic_distance(axis_angle_to_rotmat(r), axis_angle_to_rotmat(pose))[free].max())

    spline, slerp = gaps.solve_rotations(pose, free, rate, 1.0, 0.3), gaps.solve_rotations(pose, free, rate, 1.0, 0.0)
    assert torch.equal(spline[~free], pose[~free])
    assert worst(spline) < 0.05 * worst(slerp)
    assert worst(slerp) > 0.1  # rad: the case is not trivial
