"""Configuration: frozen dataclasses, files, overrides, and errors naming bad keys."""

import dataclasses
import json

import pytest

import escort_env
from escort_env.config import (
    EscortConfig,
    FormationSpec,
    load_config,
    make_config,
    save_config,
    to_dict,
    with_overrides,
)


def test_defaults_are_frozen_and_hashable():
    cfg = make_config()
    assert cfg == EscortConfig()
    hash(cfg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sim = None  # type: ignore[misc]


def test_sections_dotted_keys_and_overrides():
    cfg = make_config(sim={"control_dt": 0.002, "substeps": 2}, **{"vehicle.mass": 12.0})
    assert cfg.sim.control_dt == 0.002 and cfg.sim.physics_dt == pytest.approx(0.001) and cfg.vehicle.mass == 12.0
    cfg2 = with_overrides(cfg, ["formation.scale=0.8", "sim.current=[0.1, 0, 0]", "initial.attitude=aligned"])
    assert cfg2.formation.scale == 0.8 and cfg2.sim.current == (0.1, 0.0, 0.0) and cfg2.initial.attitude == "aligned"
    assert cfg2.build_formation().offsets[0, 0] == pytest.approx(-4.0)


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_file_round_trip(tmp_path, suffix):
    cfg = make_config(sim={"integrator": "semi_implicit"}, formation={"name": "tetrahedron"})
    path = tmp_path / f"cfg{suffix}"
    save_config(cfg, path)
    assert load_config(path) == cfg
    assert EscortConfig.from_file(path) == cfg


def test_partial_file(tmp_path):
    path = tmp_path / "partial.json"
    path.write_text(json.dumps({"sim": {"substeps": 5}}))
    cfg = load_config(path)
    assert cfg.sim.substeps == 5 and cfg.vehicle == escort_env.VehicleParams()


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: make_config(sim={"contrl_dt": 0.1}), r"unknown config key 'sim\.contrl_dt'.*control_dt"),
        (lambda: make_config(simulation={}), r"unknown config key 'simulation'.*vehicle, sim, formation, initial"),
        (lambda: make_config(**{"vehicle.mas": 1.0}), r"unknown config key 'vehicle\.mas'.*mass"),
        (lambda: with_overrides(EscortConfig(), ["sim.control_dt"]), "key=value"),
        (lambda: with_overrides(EscortConfig(), ["sim.control_dt.x=1"]), "not a section"),
        (lambda: make_config(formation={"name": "blob"}), "expected one of"),
        (lambda: make_config(sim={"substeps": -1}), "substeps"),
    ],
)
def test_bad_keys_and_values_raise_value_errors(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_unknown_key_in_a_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("sim:\n  control_dt: 0.01\n  warp: 9\n")
    with pytest.raises(ValueError, match=r"unknown config key 'sim\.warp'"):
        load_config(path)
    with pytest.raises(ValueError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")
    other = tmp_path / "cfg.toml"
    other.write_text("")
    with pytest.raises(ValueError, match=".yaml, .yml or .json"):
        load_config(other)


def test_custom_formation_and_impossible_ones():
    spec = FormationSpec(name="custom", offsets=((5, 0, 0), (0, 5, 0), (0, 0, 5), (-3, -3, -3), (0, 0, 0)))
    assert spec.build().edges.shape == (9, 2)
    flat = FormationSpec(name="custom", offsets=((5, 0, 0), (0, 5, 0), (-5, 0, 0), (0, -5, 0), (0, 0, 0)))
    with pytest.raises(ValueError, match="impossible formation"):
        flat.build()
    with pytest.raises(ValueError, match="needs offsets"):
        FormationSpec(name="custom")


def test_config_builds_a_sim():
    sim = escort_env.make_sim(formation={"name": "triangle"}, num_scenes=4)
    assert sim.num_vehicles == 3 and sim.num_scenes == 4
    assert to_dict(make_config())["sim"]["control_dt"] == 0.01


def test_overrides_read_exponent_numbers_as_numbers():
    from escort_env.config import parse_override

    assert parse_override("disturbances.acoustic.dropout=1e-3") == ("disturbances.acoustic.dropout", 1e-3)
    assert parse_override("name=spiral") == ("name", "spiral")
    # inside a list and in a file too (YAML 1.1 would give the strings "1e5" and "-2E-3")
    assert parse_override("random_field.box_max=[1e5, -2E-3, 3]") == ("random_field.box_max", [1e5, -2e-3, 3])
    assert parse_override("a='1e5'") == ("a", "1e5")  # a quoted string stays one


def test_a_yaml_file_reads_exponent_numbers_as_numbers(tmp_path):
    from escort_env.data_files import read_data_file

    path = tmp_path / "scene.yaml"
    path.write_text("sim:\n  control_dt: 5e-3\n  actuator_limits: [2e2, 2E1, 5]\n")
    assert read_data_file(path, "configuration") == {"sim": {"control_dt": 5e-3, "actuator_limits": [200.0, 20.0, 5]}}
    assert load_config(path).sim.actuator_limits == (200.0, 20.0, 5.0)
