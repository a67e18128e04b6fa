"""The held-out scene (sim=heldout): its generated files load, are the same bytes each time, and
share nothing with what sim=twin_random trains on."""

from __future__ import annotations

import numpy as np
from conftest import load_conf

from nser.sim.assets import prepare_target_mesh
from nser.sim.heldout import main, parquet_floor, write_heldout
from nser.sim.textures import rug_photo


def test_heldout_files_are_reproducible_and_load(tmp_path):
    a = write_heldout(tmp_path / "a")
    b = write_heldout(tmp_path / "b")
    for k in ("mesh", "floor"):
        assert a[k].read_bytes() == b[k].read_bytes()
    obj, info = prepare_target_mesh(
        {"mesh": str(a["mesh"]), "length_m": 0.30, "front_axis": "+x", "up_axis": "+z"},
        tmp_path / "cache",
    )
    assert obj.is_file()
    floor = parquet_floor()
    assert floor.shape == (512, 512, 3) and floor.std() > 10
    assert np.abs(floor.astype(float) - rug_photo().astype(float)).mean() > 30
    assert main(["-h"]) == 2


def test_heldout_scene_is_outside_the_training_randomisation():
    held = load_conf("sim", "heldout")
    rnd = load_conf("sim", "twin_random")["randomize"]
    assert held["target"]["mesh"] and held["floor"]["image"]
    assert not rnd["floor_images"]  # training draws no image floor, so never this one
    lt, r = held["qualities"]["low"]["lighting"], rnd["light"]
    assert not r["ambient"][0] <= lt["ambient"] <= r["ambient"][1]
    assert not r["diffuse"][0] <= lt["diffuse"] <= r["diffuse"][1]
    d = np.asarray(lt["direction"], float)
    elevation = np.degrees(np.arcsin(d[2] / np.linalg.norm(d)))
    assert elevation < r["elevation_deg"][0]
    assert all(not lo <= t <= hi for t, (lo, hi) in zip(lt["tint"], r["tint"], strict=True))
