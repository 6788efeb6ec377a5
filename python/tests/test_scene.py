"""harness.load and harness.Scene on the shared real logs (skipped with a
notice when /work/shared/data is absent), plus the loader's errors."""


import numpy as np
import pytest

import harness
from conftest import REPO

DATA = REPO.parent / "shared" / "data"
WOMD = DATA / "womd-json" / "gpudrive-test-1c365f15b70ebdbf.json"


def need(path):
    if not path.exists():
        pytest.skip(f"real data not found at {path} (see shared/data/SOURCES.md)")


def test_a_womd_json_scene_as_arrays():
    need(WOMD)
    scenes = harness.load(WOMD)
    assert len(scenes) == 1
    s = scenes[0]
    # SOURCES.md: 25 objects, 91 steps, sdc_track_index 24.
    assert (s.num_objects, s.num_steps, s.sdc) == (25, 91, 24)
    log = s.log
    assert log["x"].shape == (25, 91) and log["valid"].dtype == np.bool_
    assert log["valid"][s.sdc, s.current_index]
    obj = s.objects
    assert obj["id"].shape == (25,) and obj["type"][s.sdc] == "vehicle"
    assert len(s.map) > 0 and all(p["points"].shape[1] == 2 for p in s.map)
    assert s.route.shape[1] == 2 and len(s.route) > 1
    # The route starts at the logged ego at the current index.
    start = np.array([log["x"][s.sdc, s.current_index], log["y"][s.sdc, s.current_index]])
    assert np.linalg.norm(s.route[0] - start) < 1.0
    assert "Scene(" in repr(s)


def test_commonroad_files_give_one_scene_per_moving_vehicle():
    files = sorted((DATA / "commonroad").glob("**/*.xml"))
    if not files:
        pytest.skip(f"no CommonRoad files under {DATA / 'commonroad'}")
    scenes = harness.load(next(f for f in files if "_S-" not in f.name))
    assert len(scenes) >= 1
    assert len({s.id for s in scenes}) == len(scenes)


def test_loader_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown log format"):
        harness.load(tmp_path / "scene.bin")
    bad = tmp_path / "broken.json"
    bad.write_text("{ not json")
    with pytest.raises(ValueError, match="broken.json"):
        harness.load(bad)
    with pytest.raises(ValueError, match="missing.json"):
        harness.load(tmp_path / "missing.json")
