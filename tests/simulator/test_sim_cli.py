"""`lgr house check|generate|views|coverage|stats` through the `lgr` command's dispatch."""

from __future__ import annotations

import json

import numpy as np
import pytest
from lgr_cli.main import main as lgr
from PIL import Image

from tests.simulator.conftest import BIG_HOUSE
from tests.simulator.houses import two_rooms


def run(capsys, *argv) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as caught:
        lgr(list(argv))
    out, err = capsys.readouterr()
    return caught.value.code, out, err


def test_check_prints_rooms_objects_and_navigable_area(capsys):
    code, out, _ = run(capsys, "house", "check", str(BIG_HOUSE))
    assert code == 0
    assert "rooms: 4" in out and "Bedroom" in out and "Toilet" in out
    assert "navigable area:" in out and "all rooms reachable" in out


def test_check_fails_with_the_json_path_of_a_malformed_house(capsys, tmp_path):
    house = json.loads(BIG_HOUSE.read_text())
    house["walls"][3]["polygon"] = house["walls"][3]["polygon"][:3]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(house))
    code, _, err = run(capsys, "house", "check", str(bad))
    assert code == 2
    assert f"{bad}: $.walls[3].polygon: a wall polygon has 4 vertices" in err


def test_check_reports_an_unreachable_room(capsys, tmp_path):
    closed = tmp_path / "closed.json"
    closed.write_text(json.dumps(two_rooms(door=False)))
    code, out, _ = run(capsys, "house", "check", str(closed))
    assert code == 1
    assert "problem: room room|2 (Bathroom) is not reachable" in out


def test_generate_writes_a_house_that_checks(capsys, tmp_path):
    out_file = tmp_path / "g.json"
    code, out, _ = run(capsys, "house", "generate", "--seed", "4", "--out", str(out_file))
    assert code is None or code == 0
    assert out.startswith(f"wrote {out_file}")
    code, out, _ = run(capsys, "house", "check", str(out_file))
    assert code == 0 and "all rooms reachable" in out


def test_views_writes_rgb_depth_and_instances_for_eight_headings(capsys, tmp_path):
    code, out, _ = run(capsys, "house", "views", str(BIG_HOUSE), "--x", "7.75", "--z", "9.75", "--out", str(tmp_path))
    assert code in (None, 0) and "wrote 8 views" in out
    index = json.loads((tmp_path / "views.json").read_text())
    assert [v["heading_deg"] for v in index["views"]] == [45.0 * k for k in range(8)]
    depth = np.asarray(Image.open(tmp_path / "view2_h090_depth.png"))
    rgb = np.asarray(Image.open(tmp_path / "view2_h090_rgb.png"))
    assert depth.dtype == np.uint16 and rgb.shape == (240, 320, 3)
    assert 100 <= depth[depth > 0].min() and depth.max() <= 5000


def test_views_sheet_holds_each_views_rgb_with_its_depth_and_instances_below(capsys, tmp_path):
    sheet = tmp_path / "sheet.png"
    code, out, _ = run(capsys, "house", "views", str(BIG_HOUSE), "--x", "7.75", "--z", "9.75",
                       "--out", str(tmp_path / "views"), "--sheet", str(sheet))
    assert code in (None, 0) and "contact sheet" in out
    image = np.asarray(Image.open(sheet).convert("RGB"))
    label, h, w = 16, 240, 320
    assert image.shape == (label + 2 * (label + h + h // 2), 4 * w, 3)
    # view 7 (second row, last column): its RGB tile is the view's own RGB file
    top = label + (label + h + h // 2) + label
    rgb7 = np.asarray(Image.open(tmp_path / "views" / "view7_h315_rgb.png").convert("RGB"))
    assert np.array_equal(image[top:top + h, 3 * w:4 * w], rgb7)
    ids7 = image[top + h:top + h + h // 2, 3 * w + w // 2:4 * w]
    assert len(np.unique(ids7.reshape(-1, 3), axis=0)) > 5  # several objects in distinct colours


def test_coverage_counts_instances_and_targets_drawn_as_meshes(capsys):
    code, out, _ = run(capsys, "house", "coverage", str(BIG_HOUSE))
    assert code in (None, 0)
    assert "procthor_4room_mq1" in out and "targets  22/22" in out and out.strip().endswith("over 1 houses")


def test_stats_prints_rooms_hub_and_strata_per_house_and_over_all(capsys):
    branching = BIG_HOUSE.parent / "branching" / "report" / "branching_s2000.json"
    code, out, _ = run(capsys, "house", "stats", str(BIG_HOUSE), str(branching), "--episodes", "4")
    assert code == 0
    rows = out.splitlines()
    assert rows[0].split()[:4] == ["house", "rooms", "bed", "bath"] and "decision" in rows[0]
    assert rows[1].split()[:4] == ["procthor_4room_mq1", "4", "1", "1"]
    assert rows[2].split()[:3] == ["branching_s2000", "6", "2"]
    assert rows[3].startswith("mean of 2 houses") and rows[4].startswith("8 episodes (seed 0)")
