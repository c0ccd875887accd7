"""The viewer's layout: a blueprint of the world view, the 8 views and the text panels."""

from __future__ import annotations

import rerun.blueprint as rrb

from lgr_common.messages import MapState

from lgr_cli.observe.rerun_view.entities import TIMELINE


def blueprint(root: str, map_state: MapState | None = None, views: int = 8) -> rrb.Blueprint:
    """The default layout: the map (looking straight down on the grid of `map_state`, when
    given), the 8 views (RGB with detections, depth, instance masks), the ranking, the episode."""
    contents = {"rgb": ["$origin/rgb", "$origin/detections"], "depth": ["$origin/depth"],
                "masks": ["$origin/rgb", "$origin/instances"]}

    def view_grid(kind: str) -> rrb.Grid:
        return rrb.Grid(*[rrb.Spatial2DView(name=f"{kind} {i}", origin=f"{root}/views/{i}", contents=contents[kind])
                          for i in range(views)], grid_columns=4, name=kind)

    eye = None
    if map_state is not None and map_state.grid_info.rows and map_state.grid_info.cols:
        info = map_state.grid_info
        cx = info.origin_x + info.cols * info.resolution_m / 2
        cz = info.origin_z + info.rows * info.resolution_m / 2
        height = 1.1 * max(info.cols, info.rows) * info.resolution_m + 2.0
        # Straight down, the house's +z up the screen and +x to the right, as on the PNG pictures
        # (checked in the web viewer: with Z as the eye's up the view came out turned 180°).
        eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[cx, cz, height], look_target=[cx, cz, 0],
                                eye_up=[0, 1, 0])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(name="map", origin=f"{root}/world", eye_controls=eye),
                         rrb.Horizontal(rrb.TextDocumentView(name="episode", origin=f"{root}/episode"),
                                        rrb.TimeSeriesView(name="metrics", origin=f"{root}/metrics")),
                         row_shares=[3, 1]),
            rrb.Vertical(rrb.Tabs(view_grid("rgb"), view_grid("depth"), view_grid("masks")),
                         rrb.TextDocumentView(name="ranking", origin=f"{root}/ranking"), row_shares=[3, 2]),
            column_shares=[1, 1]),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=True,
    )
