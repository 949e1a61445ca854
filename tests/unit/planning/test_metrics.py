"""Path metrics on shapes with known answers, plus invariances."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from gcs.planning.metrics import max_curvature, path_length, total_heading_change

PI = math.pi

# An open square: 4 segments and 3 corners of π/2 each, ending where it started.
SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [0.0, 0.0]])


def rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


# -- path_length -----------------------------------------------------------------------------


def test_path_length_known_shapes() -> None:
    assert path_length([[0, 0], [3, 4]]) == 5.0
    assert path_length(SQUARE) == 8.0
    assert path_length([[0, 0], [3, 4], [3, 4], [0, 0]]) == 10.0
    assert path_length([[1, 2, 3], [1, 2, 5]]) == 2.0  # any dimension
    assert path_length([[1.0, 1.0]]) == 0.0
    assert path_length(np.zeros((0, 2))) == 0.0


# -- total_heading_change -------------------------------------------------------------------


def test_open_square_turns_three_right_angles() -> None:
    assert total_heading_change(SQUARE) == pytest.approx(3 * PI / 2, abs=1e-12)
    assert total_heading_change(SQUARE[::-1]) == pytest.approx(3 * PI / 2, abs=1e-12)  # CW
    closed_again = np.vstack([SQUARE, SQUARE[1:2]])  # one more segment: a fourth corner
    assert total_heading_change(closed_again) == pytest.approx(2 * PI, abs=1e-12)


def test_zero_length_segments_are_ignored() -> None:
    padded = np.repeat(SQUARE, [1, 3, 1, 2, 1], axis=0)
    assert total_heading_change(padded) == pytest.approx(3 * PI / 2, abs=1e-12)
    assert total_heading_change([[0, 0], [0, 0], [0, 0]]) == 0.0


def test_heading_change_straight_reversal_and_zigzag() -> None:
    assert total_heading_change([[0, 0], [1, 0], [5, 0]]) == 0.0
    assert total_heading_change([[0, 0], [2, 0], [1, 0]]) == pytest.approx(PI)
    # zigzag of ±45° segments: each corner turns 90°, left and right both count
    zig = np.array([[0, 0], [1, 1], [2, 0], [3, 1], [4, 0]], float)
    assert total_heading_change(zig) == pytest.approx(3 * PI / 2)
    assert total_heading_change([[0, 0], [1, 0]]) == 0.0


@pytest.mark.parametrize("n", [3, 5, 8, 64])
def test_regular_polygon_turns(n: int) -> None:
    ang = 2 * PI * np.arange(n + 1) / n
    poly = np.column_stack([np.cos(ang), np.sin(ang)])  # n segments, n − 1 corners
    assert total_heading_change(poly) == pytest.approx((n - 1) * 2 * PI / n)


# -- max_curvature ---------------------------------------------------------------------------


def test_right_angle_triple_and_straight_line() -> None:
    # circumradius of the right triangle (0,0), (1,0), (1,1) is half the hypotenuse
    assert max_curvature([[0, 0], [1, 0], [1, 1]]) == pytest.approx(math.sqrt(2))
    assert max_curvature(SQUARE) == pytest.approx(math.sqrt(2) / 2)
    assert max_curvature([[0, 0], [1, 0], [3, 0], [7, 0]]) == 0.0
    assert max_curvature([[0, 0], [1, 1]]) == 0.0


@pytest.mark.parametrize("r", [0.5, 7.5, 120.0])
def test_uniform_circle_has_curvature_one_over_r(r: float) -> None:
    ang = np.linspace(0.0, 2 * PI, 73)
    circle = np.column_stack([r * np.cos(ang), r * np.sin(ang)]) + np.array([40.0, -3.0])
    assert max_curvature(circle) == pytest.approx(1.0 / r, rel=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    r=st.floats(0.1, 1e3),
    angles=st.lists(st.floats(0.0, 2 * PI), min_size=3, max_size=40, unique=True),
    cx=st.floats(-1e3, 1e3),
    cy=st.floats(-1e3, 1e3),
)
def test_any_points_on_a_circle_have_curvature_one_over_r(r, angles, cx, cy) -> None:
    ang = np.sort(np.asarray(angles))
    # distinct points on the circle, chords well above rounding (0 and 2π are the same point)
    assume(np.min(np.diff(ang)) > 1e-3 and 2 * PI - (ang[-1] - ang[0]) > 1e-3)
    pts = np.column_stack([cx + r * np.cos(ang), cy + r * np.sin(ang)])
    assert max_curvature(pts) == pytest.approx(1.0 / r, rel=1e-6)


def test_reversals_and_duplicates() -> None:
    # collinear reversals, partial or exact back-track: Menger curvature 0 (the circumcircle
    # is a line); total_heading_change is what reports them, π each
    for back in ([[0, 0], [2, 0], [1, 0]], [[0, 0], [2, 0], [0, 0]], [[0, 0], [2, 0], [-1, 0]]):
        assert max_curvature(back) == 0.0
        assert total_heading_change(back) == pytest.approx(PI)
    # a near back-track off the line is a tight circle through a and b: κ → 2/|ab|
    assert max_curvature([[0, 0], [2, 0], [0, 1e-6]]) == pytest.approx(1.0, rel=1e-6)
    # repeated vertices neither create nan nor change the answer
    dup = [[0, 0], [1, 0], [1, 0], [1, 1], [1, 1]]
    assert max_curvature(dup) == pytest.approx(math.sqrt(2))
    assert max_curvature([[3, 3], [3, 3], [3, 3]]) == 0.0


# -- invariances and validation -------------------------------------------------------------

paths = st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=25).map(
    lambda pts: np.asarray(pts, float)
)


@settings(max_examples=100, deadline=None)
@given(
    p=paths,
    theta=st.floats(-PI, PI),
    shift=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
    scale=st.floats(0.1, 10.0),
)
def test_rigid_motion_invariance_and_scaling(p, theta, shift, scale) -> None:
    # Keep away from ill-conditioned input: near-zero segments (heading undefined) and
    # near back-tracks, where Menger curvature jumps between ~2/|ab| and 0 as c → a.
    assume(np.min(np.linalg.norm(np.diff(p, axis=0), axis=1)) > 0.05)
    assume(p.shape[0] < 3 or np.min(np.linalg.norm(p[2:] - p[:-2], axis=1)) > 0.05)
    q = p @ rot(theta).T + np.asarray(shift)
    assert path_length(q) == pytest.approx(path_length(p), rel=1e-9, abs=1e-9)
    assert total_heading_change(q) == pytest.approx(total_heading_change(p), abs=1e-6)
    k = max_curvature(p)
    assert max_curvature(q) == pytest.approx(k, rel=1e-5, abs=1e-6)
    assert path_length(scale * p) == pytest.approx(scale * path_length(p), rel=1e-9, abs=1e-9)
    assert max_curvature(scale * p) == pytest.approx(k / scale, rel=1e-6, abs=1e-6)
    assert 0.0 <= total_heading_change(p) <= (p.shape[0] - 2) * PI + 1e-9


@pytest.mark.parametrize("fn", [path_length, total_heading_change, max_curvature])
def test_rejects_bad_shapes_and_non_finite(fn) -> None:
    with pytest.raises(ValueError):
        fn(np.zeros(4))
    with pytest.raises(ValueError):
        fn([[0.0, 0.0], [np.nan, 1.0]])


@pytest.mark.parametrize("fn", [total_heading_change, max_curvature])
def test_planar_metrics_need_two_columns(fn) -> None:
    with pytest.raises(ValueError, match=r"\(K, 2\)"):
        fn(np.zeros((4, 3)))
