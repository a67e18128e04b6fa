"""The procedural training cars (nser.sim.cars): reproducible, shipped as generated, listed in
sim=twin_random, loadable, with their front cues at the front; the racecar stays in the list."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOT, load_conf

from nser.sim.assets import prepare_target_mesh
from nser.sim.cars import DEFAULT_DIR, DEFAULT_N, KINDS, main, procedural_car, write_cars
from nser.sim.twin import URDF_TARGET, Twin, check_scene


@pytest.mark.slow
def test_shipped_cars_are_the_generators_and_twin_random_lists_them(tmp_path):
    made = write_cars(tmp_path / "cars", DEFAULT_N)
    shipped = ROOT / DEFAULT_DIR
    for name, p in made.items():
        if name.endswith(".glb"):
            assert (shipped / name).read_bytes() == p.read_bytes(), name
    listed = yaml.safe_load((shipped / "cars.yaml").read_text())
    mesh = load_conf("sim", "twin_random")["target"]["mesh"]
    assert mesh[0] == URDF_TARGET and mesh[1:] == listed
    kinds = {procedural_car(i, list(KINDS)[i % len(KINDS)])[1]["kind"] for i in range(DEFAULT_N)}
    assert kinds == set(KINDS)
    assert main(["--n"]) == 2 and main(["-h"]) == 2
    assert main(["--exposed", "1.5"]) == 2 and main(["--exposed"]) == 2


@pytest.mark.parametrize("kind", list(KINDS))
def test_each_kind_loads_at_its_length_with_lights_front_and_back(tmp_path, kind):
    scene, draw = procedural_car(3, kind)
    glb = tmp_path / "car.glb"
    glb.write_bytes(scene.export(file_type="glb"))
    obj, info = prepare_target_mesh({"mesh": str(glb), "length_m": draw["length_m"]}, tmp_path)
    assert obj.is_file()
    assert info["extents_m"][0] == pytest.approx(draw["length_m"], rel=0.03)
    assert info["extents_m"][0] > info["extents_m"][1] > 0  # longer than wide
    # the tail lights (red) sit at the back, the headlights (white/yellow) at the front
    red = [
        g for g in scene.geometry.values() if tuple(g.visual.face_colors[0][:3]) == (200, 20, 25)
    ]
    lamps = [g for g in scene.geometry.values() if g.visual.face_colors[0][2] in (225, 120)]
    assert red and lamps
    assert max(g.centroid[0] for g in red) < 0 < min(g.centroid[0] for g in lamps)
    assert np.all(np.isfinite(scene.bounds))


def test_exposed_stance_shows_tyres_beside_an_undercut_body():
    """Tyres stand out of an exposed car's body, which is narrower at its bottom than at its sill;
    a flush car's tyres stay inside its body. ``exposed_p`` mixes the two (the shipped family,
    0.6); with 0 every car is flush, and a car's length does not depend on its stance."""
    flush = [procedural_car(i, "sedan", 0.0)[1] for i in range(DEFAULT_N)]
    assert {d["stance"] for d in flush} == {"flush"}
    shipped = [procedural_car(i, "sedan")[1] for i in range(DEFAULT_N)]
    assert {d["stance"] for d in shipped} == {"exposed", "flush"}
    assert [d["length_m"] for d in shipped] == [d["length_m"] for d in flush]
    for seed in range(12):
        scene, draw = procedural_car(seed, "estate", 0.6)
        geoms = list(scene.geometry.values())
        body = geoms[0]  # the body prism comes first
        tyres = [g for g in geoms if tuple(g.visual.face_colors[0][:3]) == (22, 22, 22)]
        assert len(tyres) == 4
        tyre_y = max(abs(g.bounds[:, 1]).max() for g in tyres)
        half_w = body.bounds[1, 1]
        z0 = body.bounds[0, 2]
        bottom = body.vertices[body.vertices[:, 2] < z0 + 1e-6]
        if draw["stance"] == "exposed":
            assert tyre_y > half_w + 0.005 * draw["length_m"]
            assert abs(bottom[:, 1]).max() < 0.9 * half_w
            assert z0 >= 0.06 * draw["length_m"] - 1e-9  # raised: the floor shows under it
        else:
            assert tyre_y < half_w + 0.02 * draw["length_m"]
            assert abs(bottom[:, 1]).max() == pytest.approx(half_w)
        assert scene.extents[0] > scene.extents[1]  # still longer than wide


@pytest.mark.slow
def test_urdf_entry_is_the_racecar_and_the_scene_is_recorded(tmp_path, camera_cfg):
    sim = load_conf("sim", "twin")
    cars = write_cars(tmp_path / "c", 1)
    sim["target"] = {
        **sim["target"],
        "mesh": [URDF_TARGET, {"mesh": str(cars["car_00.glb"]), "length_m": 0.3}],
        "cache_dir": str(tmp_path / "cache"),
    }
    inputs = check_scene(sim, camera_cfg)
    assert inputs.targets[0] == (None, None) and inputs.targets[1][0].endswith(".obj")
    small = {**camera_cfg, "width": 64, "height": 36}
    with Twin({**sim, "target": {**sim["target"], "pick": 0}}, small) as t:
        assert t.describe() == {"target": sim["car"]["urdf"]}
    with Twin({**sim, "target": {**sim["target"], "pick": 1}}, small) as t:
        assert Path(t.describe()["target"]).name == "car_00.glb"
        assert t.render(-1.12, 0.0, 1.1, 0.0).mask.any()
