"""Echo confirmation (an echo is mapped only when a neighbouring ping of the sweep agrees) and
the offset of echoes at a depth edge."""

from __future__ import annotations

import numpy as np
import pytest

from dani_hil.mapping.echoes import confirmed_echoes, edge_offsets, slope_offsets
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.integrate import SonarReadings, integrate
from dani_hil.protocol import SonarStatus
from mock_device.sonar import SonarModel, SonarParams


def test_a_run_of_equal_ranges_is_kept_and_a_lone_echo_is_not() -> None:
    z = [1.00, 1.01, 0.99, 3.0, 2.40, 3.0, 1.50]
    echo = [True, True, True, False, True, False, True]
    assert confirmed_echoes(z, echo, 0.05).tolist() == [
        True,
        True,
        True,
        False,
        False,
        False,
        False,
    ]


def test_neighbours_must_agree_within_the_tolerance() -> None:
    z = np.array([1.0, 1.3, 1.6, 1.65])  # a mirror bounce changes its range from ping to ping
    echo = np.ones(4, bool)
    assert confirmed_echoes(z, echo, 0.1).tolist() == [False, False, True, True]
    assert confirmed_echoes(z, echo, 0.35).all()


def test_no_echo_never_confirms_and_short_sequences_work() -> None:
    assert confirmed_echoes([1.0, 1.0], [True, False], 0.1).tolist() == [False, False]
    assert confirmed_echoes([1.0], [True], 0.1).tolist() == [False]
    assert confirmed_echoes([], [], 0.1).tolist() == []


def test_a_tolerance_per_reading_uses_the_larger_of_a_pair() -> None:
    z = [1.0, 1.06, 2.50, 2.58]  # range noise grows with the range
    echo = [True] * 4
    tolerance = [0.05, 0.05, 0.09, 0.09]
    assert confirmed_echoes(z, echo, tolerance).tolist() == [False, False, True, True]
    assert confirmed_echoes(z, echo, [0.05, 0.07, 0.09, 0.09]).tolist() == [True, True, True, True]


def test_an_echo_at_a_depth_edge_is_turned_toward_the_ping_that_agrees() -> None:
    angles = np.radians([0.0, 3.0, 6.0, 9.0, 12.0, 15.0])
    z = [2.5, 1.50, 1.51, 1.50, 2.6, 1.0]
    echo = [True] * 6
    out = np.degrees(edge_offsets(z, echo, 0.03, angles, 0.2, np.radians(4.0)))
    # 1: the ping before sees past it, the one after agrees; 3: the other way round; 4 and 5
    # agree with nothing (5 is nearer than 4: it looks at something else, not past 4)
    assert np.allclose(out, [0.0, 4.0, 0.0, -4.0, 0.0, 0.0])
    # a silent neighbour sees past too; the sweep coming back turns the sign with it
    back = np.radians([9.0, 6.0, 3.0])
    out = np.degrees(edge_offsets([1.5, 1.5, 1.5], [False, True, True], 0.03, back, 0.2, 0.07))
    assert np.allclose(out, [0.0, -np.degrees(0.07), 0.0])
    # a farther neighbour within the jump is the same surface at a slant: no edge
    assert not edge_offsets([1.5, 1.5, 1.65], [True] * 3, 0.03, angles[:3], 0.2, 0.07).any()
    assert edge_offsets([1.0], [True], 0.03, [0.0], 0.2, 0.07).tolist() == [0.0]


def test_offsetting_edge_echoes_keeps_a_corner_out_of_the_gap_beside_it() -> None:
    # A box corner at (1.5, 0.0) seen from the origin across a gap: the mock's sonar (cone,
    # corner echoes, no noise) sweeps -30..30 deg in 3 deg steps; the box lies at y < 0.
    box = np.array([[1.5, 0.0], [2.1, 0.0], [2.1, -0.6], [1.5, -0.6]])
    segments = np.array([[*box[i], *box[(i + 1) % 4]] for i in range(4)])
    sonar = SonarModel(SonarParams(noise=False, multipath=False), segments, box)
    rng = np.random.default_rng(0)
    angles = np.radians(np.arange(-30.0, 31.0, 3.0))
    readings = [sonar.measure(0.0, 0.0, 0.0, float(a), rng, noise=False) for a in angles]
    z = np.array([r.range_m for r in readings])
    echo = np.array([r.status == SonarStatus.OK for r in readings])

    def gap_cells(offset_rad: float) -> int:
        offsets = edge_offsets(z, echo, 0.03, angles, 0.2, offset_rad)
        grid = OccupancyGrid.empty(3.0, 3.0, 0.1, (-0.5, -1.5))
        batch = SonarReadings.from_arrays(0.0, 0.0, angles[echo], z[echo], False, 0.0, 1.0,
                                          offsets[echo])  # fmt: skip
        integrate(grid, batch)
        occupied = grid.probability() >= 0.65  # what the planner takes for an obstacle
        rows, cols = np.nonzero(occupied)
        x = grid.origin_xy_m[0] + (cols + 0.5) * grid.resolution_m
        y = grid.origin_xy_m[1] + (rows + 0.5) * grid.resolution_m
        assert ((np.abs(x - 1.5) < 0.1) & (y > 0.0) & (y < 0.1)).any()  # the corner's cell
        return int((y > 0.1).sum())  # cells wholly above the corner's cell: in the gap

    assert gap_cells(0.0) >= 1  # on the axis the corner's arc reaches into the gap
    assert gap_cells(np.radians(4.0)) == 0


@pytest.mark.parametrize("sensors", [1, 6])  # one table, and the stacked tables of many buckets
def test_an_offset_bump_lies_off_the_axis_and_inside_the_cone(sensors: int) -> None:
    x = 0.013 * np.arange(sensors)  # different sub-cell positions
    grid = OccupancyGrid.empty(3.0, 3.0, 0.1, (-0.5, -1.5))
    readings = SonarReadings.from_arrays(x, 0.0, 0.0, 1.5, False, 0.0, 1.0, np.radians(6.0))
    integrate(grid, readings)
    rows, cols = np.nonzero(grid.log_odds > 0)
    cx = grid.origin_xy_m[0] + (cols + 0.5) * grid.resolution_m
    cy = grid.origin_xy_m[1] + (rows + 0.5) * grid.resolution_m
    bearing = np.degrees(np.arctan2(cy, cx))
    assert bearing.size and bearing.max() <= 7.5 + 2.0  # the cone, plus a cell's footprint
    peak = np.unravel_index(np.argmax(grid.log_odds), grid.log_odds.shape)
    peak_y = grid.origin_xy_m[1] + (peak[0] + 0.5) * grid.resolution_m
    assert 0.1 < peak_y < 0.2  # 1.5 m x tan 6 deg = 0.16 m off the axis, not on it


def test_slope_offsets_point_to_where_an_oblique_face_comes_nearer() -> None:
    # A sweep in +3 degree steps over a face whose range grows with the angle (its normal lies
    # toward the smaller angles), then a flat stretch, a jump to another surface, a silence.
    z = [1.00, 1.05, 1.10, 1.15, 1.15, 1.15, 1.60, 1.61, 1.62, 1.63]
    echo = [True] * 9 + [False]
    angles = np.radians(np.arange(10) * 3.0)
    out = np.degrees(slope_offsets(z, echo, angles, 0.04, 0.2, np.radians(5.0)))
    # readings 1 and 2: steady growth by 0.10 m: toward the smaller angles; 3: 1.10 -> 1.15
    # is only 0.05 m but steady (>= 0.04); 4: flat; 5, 6: beside the jump; 7: 0.02 m only;
    # 8: its next ping is silent; the ends have one neighbour
    assert out.round(6).tolist() == [0, -5, -5, -5, 0, 0, 0, 0, 0, 0]
    # the same sweep taken the other way round: the offsets follow the angles
    back = np.radians(np.arange(10)[::-1] * 3.0)
    assert np.degrees(slope_offsets(z, echo, back, 0.04, 0.2, np.radians(5.0)))[1] == 5.0
    # a change below min_change_m or one that turns back is no slope
    assert not slope_offsets([1.0, 1.02, 1.04], [True] * 3, angles[:3], 0.05, 0.2, 0.1).any()
    assert not slope_offsets([1.0, 1.1, 1.0], [True] * 3, angles[:3], 0.04, 0.2, 0.1).any()
