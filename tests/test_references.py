"""References: geometry and timing against the definitions, and every bad input refused."""

import math

import numpy as np
import pytest

from lqtrack.errors import InputError
from lqtrack.model import references as refs


def test_polyline_timing_speed_and_corners():
    W = [[0.0, 0.0], [0.3, 0.4], [0.3, 1.4]]  # legs of 0.5 and 1.0
    ref = refs.polyline(W, 0.5, 0.01, t_start=1.0, dwell=0.2, t_end=5.0)
    assert ref.J == 2 and ref.N == 501
    np.testing.assert_array_equal(ref.t, np.arange(501) * 0.01)
    # at rest, leg 1 (1 s), dwell (0.2 s), leg 2 (2 s), at rest
    np.testing.assert_allclose(ref.corners, [1.0, 2.0, 2.2, 4.2], rtol=0, atol=1e-12)
    k = np.searchsorted(ref.t, 1.5 - 1e-9)
    np.testing.assert_allclose(ref.r[k], [0.15, 0.2], atol=1e-12)
    speed = np.linalg.norm(np.diff(ref.r, axis=0), axis=1) / 0.01
    moving = (ref.t[:-1] > 1.0 + 1e-9) & (ref.t[1:] < 2.0 - 1e-9)
    np.testing.assert_allclose(speed[moving], 0.5, rtol=1e-12)
    np.testing.assert_allclose(ref.r[-1], W[-1], atol=1e-15)
    assert ref.rddot is None and ref.rdot is not None
    np.testing.assert_allclose(np.linalg.norm(ref.rdot[:-1][moving], axis=1), 0.5, rtol=1e-12)
    assert ref.path_distance(ref.r).max() < 1e-15
    assert [s.kind for s in ref.segments] == ["dwell", "line", "dwell", "line", "dwell"]


def test_polyline_blend_is_parabolic_and_cuts_the_corner_by_v_tb_over_8():
    tb, v = 0.2, 1.0
    ref = refs.polyline(
        [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], v, 0.001, t_start=1.0, blend=tb, t_end=4.0
    )
    assert ref.rddot is not None
    # rdot continuous, rddot = velocity change / tb inside the blends, 0 elsewhere
    assert np.abs(np.diff(ref.rdot, axis=0)).max() <= 1.0 / tb * 0.001 + 1e-12
    assert set(np.round(np.unique(np.abs(ref.rddot)), 9)) <= {0.0, 5.0}
    # derivative consistency: central difference of r equals the mean of rdot
    d = np.diff(ref.r, axis=0) / ref.T
    np.testing.assert_allclose(d, 0.5 * (ref.rdot[1:] + ref.rdot[:-1]), atol=1e-10)
    # a 90-degree corner blended at speed v for tb misses the corner point by v tb / 8
    # along each axis: distance sqrt(2) v tb / 8 from (1, 0)
    gap = np.linalg.norm(ref.r - [1.0, 0.0], axis=1).min()
    assert abs(gap - math.sqrt(2) * v * tb / 8) < 1e-6
    assert abs(ref.path_distance(ref.r).max() - v * tb / 8) < 1e-6


def test_sawtooth_is_a_triangle_wave_with_velocity_pm_v():
    A, v, T = 0.25, 0.5, 0.01
    ref = refs.sawtooth(A, v, 2, T, t_start=0.5, t_end=5.0)
    assert ref.J == 1
    assert abs(ref.r.max() - A) < 1e-12 and abs(ref.r.min() + A) < 1e-12
    np.testing.assert_allclose(ref.corners, [0.5, 1.0, 2.0, 3.0, 4.0, 4.5], atol=1e-12)
    slope = np.diff(ref.r[:, 0]) / T
    inside = ~np.any(
        [(ref.t[:-1] < c + 1e-9) & (ref.t[1:] > c - 1e-9) for c in ref.corners], axis=0
    )
    moving = (ref.t[:-1] > 0.5) & (ref.t[1:] < 4.5)
    np.testing.assert_allclose(np.abs(slope[inside & moving]), v, rtol=1e-9)
    np.testing.assert_allclose(ref.r[ref.t < 0.5], 0.0, atol=0)
    np.testing.assert_allclose(ref.r[ref.t > 4.5 + 1e-9], 0.0, atol=1e-12)
    assert set(np.unique(ref.rdot)) == {-v, 0.0, v}
    with pytest.raises(InputError, match="geometric path"):
        ref.path_distance(ref.r)


def test_line_arc_path_of_section_5():
    ref = refs.line_arc_path()
    assert ref.J == 2 and ref.T == 0.01
    assert np.all(ref.r[ref.t < 1.0] == 0.0)  # at rest until t_start = 1.0
    kinds = [s.kind for s in ref.segments]
    assert kinds[:5] == ["dwell", "line", "line", "arc", "line"]
    assert kinds[5:] in ([], ["dwell"])  # rest from the end of the motion to the next sample
    arc = ref.segments[3]
    assert arc.radius == 0.5
    on_arc = (ref.t > arc.t_start) & (ref.t < arc.t_end)
    dist = np.linalg.norm(ref.r[on_arc] - np.array(arc.center), axis=1)
    np.testing.assert_allclose(dist, 0.5, rtol=1e-13)
    # path speed ds/dt = 1: rdot has unit norm while moving; chords are a little shorter
    moving = (ref.t >= 1.0) & (ref.t < ref.corners[-1])
    np.testing.assert_allclose(np.linalg.norm(ref.rdot[moving], axis=1), 1.0, rtol=1e-13)
    # one sharp corner (velocity turns 90 degrees) and tangent line-arc joints (no jump)
    line1, line2 = ref.segments[1], ref.segments[2]
    k_c = np.searchsorted(ref.t, line1.t_end - 1e-9)
    assert abs(ref.rdot[k_c - 1] @ ref.rdot[k_c + 1]) < 1e-12
    for t_joint in (arc.t_start, arc.t_end):
        k = np.searchsorted(ref.t, t_joint)
        assert np.linalg.norm(ref.rdot[k] - ref.rdot[k - 1]) < 1.0 * 0.01 / 0.5 + 1e-12
    assert line2.t_end == arc.t_start
    assert ref.path_distance(ref.r).max() < 1e-13
    np.testing.assert_allclose(ref.path_distance([[0.25, 0.1]]), [0.1], atol=1e-15)
    extent = ref.r.max(axis=0) - ref.r.min(axis=0)
    assert np.all(extent <= 1.0 + 1e-12) and np.all(extent >= 0.9)
    # the geometry is configurable to fit a workspace
    moved = refs.line_arc_path(start=(0.8, -0.3), heading=math.pi / 2, first=0.3)
    np.testing.assert_allclose(moved.r[0], [0.8, -0.3])


def test_samples_and_csv_resampling(tmp_path):
    f = tmp_path / "ref.csv"
    f.write_text("t,q1,q2\n0.0,0.0,1.0\n0.015,0.3,1.0\n# comment\n\n0.05,1.0,0.0\n")
    ref = refs.from_csv(f, 0.01)
    np.testing.assert_allclose(ref.t, [0.0, 0.01, 0.02, 0.03, 0.04, 0.05], atol=1e-15)
    # linear interpolation between the given times
    expect1 = np.interp(ref.t, [0.0, 0.015, 0.05], [0.0, 0.3, 1.0])
    expect2 = np.interp(ref.t, [0.0, 0.015, 0.05], [1.0, 1.0, 0.0])
    np.testing.assert_allclose(ref.r, np.stack([expect1, expect2], -1), atol=1e-15)
    g = tmp_path / "nohead.csv"
    g.write_text("1.0, 2.0\n1.5, 3.0\n")
    ref2 = refs.from_csv(g, 0.25)
    assert ref2.t0 == 1.0 and ref2.N == 3
    np.testing.assert_allclose(ref2.r[:, 0], [2.0, 2.5, 3.0])


@pytest.mark.parametrize(
    "text,match",
    [
        ("", "empty file"),
        ("t,q\n", "too few points"),
        ("t,q\n0,1\n", "too few points"),
        ("0,1\n0.1,2\n0.1,3\n", r":3: duplicate time"),
        ("0,1\n0.2,2\n0.1,3\n", r":3: time 0.1 s goes backwards"),
        ("0,1\n0.1,nan\n", r":2: column 2 is 'nan'"),
        ("0,1\n0.1,inf\n", r":2: column 2 is 'inf'"),
        ("t,q\n0,1\n0.1,x\n", r":3: column 2 is not a number"),
        ("0,x\n0.1,1\n", r":1: column 2 is not a number"),
        ("0,1\n0.1,2,3\n", r":2: expected 2 columns, got 3"),
        ("0\n1\n", "at least one axis column"),
        ("0,1\n0.001,2\n", "less than one sample period"),
    ],
)
def test_csv_bad_input_names_file_line_and_problem(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        refs.from_csv(f, 0.01)
    assert str(f) in str(info.value)


def test_bad_reference_arguments_are_refused():
    with pytest.raises(InputError, match="speed"):
        refs.polyline([[0.0], [1.0]], 0.0, 0.01)
    with pytest.raises(InputError, match="closer than one sample"):
        refs.polyline([[0.0], [1.0], [1.0 + 1e-4]], 1.0, 0.01)
    with pytest.raises(InputError, match="closer than one sample"):
        refs.polyline([[0.0], [0.0]], 1.0, 0.01)
    with pytest.raises(InputError, match="period"):
        refs.polyline([[0.0], [1.0]], 1.0, 0.0)
    with pytest.raises(InputError, match="NaN"):
        refs.polyline([[0.0], [np.nan]], 1.0, 0.01)
    with pytest.raises(InputError, match="blend"):
        refs.polyline([[0.0], [1.0], [0.0]], 1.0, 0.01, t_start=1.0, blend=2.0)
    with pytest.raises(InputError, match="t_start"):
        refs.polyline([[0.0], [1.0]], 1.0, 0.01, blend=0.2)  # would start before t0
    with pytest.raises(InputError, match="t_end"):
        refs.polyline([[0.0], [1.0]], 1.0, 0.01, t_end=0.5)
    with pytest.raises(InputError, match="velocity"):
        refs.sawtooth(0.2, 0.0, 1, 0.01)
    with pytest.raises(InputError, match="periods"):
        refs.sawtooth(0.2, 0.5, 1.5, 0.01)
    with pytest.raises(InputError, match="R"):
        refs.line_arc_path(R=-1.0)
    with pytest.raises(InputError, match="arc"):
        refs.line_arc_path(arc=0.0)
    with pytest.raises(InputError, match="NaN"):
        refs.samples([0.0, np.inf], 0.01)
