from pathlib import Path

import pytest

from graspstate.sim.objects import SHAPES, ObjectSpec, load_catalogue


def test_catalogue_has_sixteen_objects_of_all_shapes(catalogue):
    assert len(catalogue.objects) == 16
    assert {o.shape for o in catalogue.objects.values()} == set(SHAPES)
    assert len(catalogue.held_out) == 3 and set(catalogue.held_out) <= set(catalogue.objects)
    assert len(catalogue.train_names) == 13


def test_catalogue_thresholds_leave_room_for_three_labels(catalogue):
    for spec in catalogue.objects.values():
        # light, like the real GSA objects: the RG2's least force nearly carries them (sliding
        # comes from a loose width), and crushing them needs a force well inside the RG2's range
        assert 1.0 < spec.estimated_slip_force_n() < 6.0, spec.name
        assert 2 * spec.estimated_slip_force_n() < spec.estimated_damage_force_n() < 40.0, spec.name


def _spec(**over):
    params = dict(name="x", shape="box", size_mm=(50, 50, 50), mass_kg=0.3, young_pa=3e4, poisson=0.3,
                  damping=0.002, friction=0.3, damage_limit_mm=10)
    params.update(over)
    return ObjectSpec(**params)


@pytest.mark.parametrize("field,value,message", [
    ("shape", "torus", "shape"),
    ("size_mm", (120, 50, 50), "grasp-axis"),
    ("mass_kg", -1, "mass_kg"),
    ("damage_limit_mm", 40, "damage_limit_mm"),
    ("young_pa", "soft", "young_pa"),
])
def test_bad_object_fields_are_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        _spec(**{field: value})


def test_yaml_errors_name_the_file_and_field(tmp_path: Path):
    bad = tmp_path / "cat.yaml"
    bad.write_text("objects:\n  a: {shape: box, size_mm: [50, 50, 50], mass_kg: 0.3, young_pa: 3.0e4, poisson: 0.3,"
                   " damping: 0.0, friction: 0.3, damage_limit_mm: 10, colour: red}\n")
    with pytest.raises(ValueError, match=r"cat\.yaml.*objects\.a.*colour"):
        load_catalogue(bad)
    bad.write_text("held_out: [nope]\nobjects: {}\n")
    with pytest.raises(ValueError, match="nope"):
        load_catalogue(bad)
    with pytest.raises(KeyError, match="unknown object"):
        load_catalogue().get("nope")
