"""The final-map picture: cropped to the house, a legend and a scale bar, and the grid,
frontiers, path (coloured by time), start, viewpoints and target drawn where they are."""

from __future__ import annotations

import numpy as np

from lgr_eval.results.pictures import (
    FRONTIER, LEGEND_W, START, TARGET, TITLE_H, UNKNOWN, Layout, render, time_colour,
)
from lgr_common.messages import CellState, RobotPose

from tests.navigator.navigator_world import frontier, map_state, room, target


def test_render_draws_everything_in_place_cropped_with_a_legend() -> None:
    grid = np.full((100, 100), CellState.UNKNOWN, dtype=np.uint8)
    grid[:40, :40] = room()  # the house: 4 m x 4 m in the corner of a 10 m x 10 m grid
    state = map_state(grid, RobotPose(x=1, z=1), frontiers=[frontier(1, (10, 30))], objects=[target("toilet", 3, 3)])
    footprint = np.array([[2.5, 2.5], [3.5, 2.5], [3.5, 3.5], [2.5, 3.5]])
    trajectory = [(1.0, 1.0), (1.0, 2.0), (1.0, 3.0)]
    viewpoints = [(1.0, 1.0), (1.0, 3.0)]
    picture = render(state, trajectory, [footprint], "toilet", "title", viewpoints)
    image = np.asarray(picture)
    layout = Layout.fit(state, trajectory + viewpoints + [tuple(p) for p in footprint])
    width, height = layout.size
    # Cropped to the 40 known cells and a 0.6 m margin (6 cells), not the 100-cell grid.
    assert (layout.rows, layout.cols) == ((0, 46), (0, 46))
    assert image.shape == (max(height, 420) + TITLE_H, width + LEGEND_W, 3)

    def pixel(x: float, z: float) -> tuple[int, ...]:
        u, v = layout.px(x, z)
        return tuple(image[TITLE_H + int(v), int(u)])

    assert pixel(3.05, 1.05) == FRONTIER  # cell (row 10, col 30)
    assert pixel(2.5, 3.0) == TARGET  # the footprint's left edge
    assert pixel(2.0, 2.0) == (255, 255, 255)  # free
    assert pixel(4.3, 2.0) == UNKNOWN  # the margin
    assert pixel(1.0, 1.5) == time_colour(0.0)  # the path's first segment: its start colour
    assert pixel(1.0, 2.6) == time_colour(1.0)  # the last: its end colour
    def around(x: float, z: float, colour) -> int:
        u, v = layout.px(x, z)
        patch = image[TITLE_H + int(v) - 8: TITLE_H + int(v) + 9, int(u) - 8: int(u) + 9]
        return int((patch == colour).all(axis=-1).sum())

    assert around(1.0, 1.0, START) > 30  # the start marker
    assert around(1.0, 2.0, START) == 0
    assert around(1.0, 3.0, (0, 0, 0)) > 30  # the end marker
    legend = image[TITLE_H:, width:]
    assert (legend == FRONTIER).all(axis=-1).any() and (legend == TARGET).all(axis=-1).any()
    bar_row = image[TITLE_H + height - 14, : width // 2]
    black = (bar_row == 0).all(axis=-1)
    metres = black.sum() * 0.1 / layout.scale  # the scale bar, measured in metres
    assert abs(metres - 1.0) < 0.1 or abs(metres - 2.0) < 0.15


def test_time_colours_run_from_dark_to_light() -> None:
    assert time_colour(0.0) == (40, 30, 120) and time_colour(1.0) == (250, 220, 30)
    assert sum(time_colour(0.2)) < sum(time_colour(0.8))
