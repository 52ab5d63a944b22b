"""Splits by object: reference test objects, seeded choices, no test object ever in train/val."""

from __future__ import annotations

import pytest

from graspstate.data.splits import REFERENCE_TEST_OBJECTS, Split, make_split

GSA_OBJECTS = ["appbox", "baisui", "bingho", "cesbon", "cokele", "haitun", "jianjo", "meinad",
               "nongf1", "nongfu", "pacup1", "pacup2", "songsu", "zhijin", "obj15", "obj16"]


def assert_disjoint_cover(split: Split, objects):
    assert not set(split.test) & (set(split.train) | set(split.val))
    assert not set(split.train) & set(split.val)
    assert sorted(split.objects) == sorted(set(objects))


def test_reference_test_objects_when_present():
    split = make_split(GSA_OBJECTS, val_count=2, seed=0)
    assert split.test == tuple(sorted(REFERENCE_TEST_OBJECTS))
    assert len(split.val) == 2 and len(split.train) == 11
    assert_disjoint_cover(split, GSA_OBJECTS)


@pytest.mark.parametrize("seed", range(20))
def test_no_test_object_leaks_for_any_seed(seed):
    objects = [f"o{i}" for i in range(9)]
    split = make_split(objects, val_count=2, seed=seed)
    assert len(split.test) == 3 and len(split.val) == 2 and len(split.train) == 4
    assert_disjoint_cover(split, objects)
    named = make_split(GSA_OBJECTS, test_objects=["zhijin", "appbox"], val_count=3, seed=seed)
    assert named.test == ("appbox", "zhijin")
    assert_disjoint_cover(named, GSA_OBJECTS)


def test_seeded_choice_is_reproducible_and_varies():
    objects = [f"o{i}" for i in range(10)]
    assert make_split(objects, seed=3) == make_split(objects, seed=3)
    assert len({make_split(objects, seed=s).test for s in range(10)}) > 1


def test_partial_reference_set_falls_back_to_seeded_choice():
    objects = ["cesbon", "nongf1", "a", "b", "c", "d"]  # songsu absent
    split = make_split(objects, val_count=1, seed=1)
    assert "seeded" in split.note and len(split.test) == 3


def test_too_few_objects_is_a_clear_error():
    with pytest.raises(ValueError, match=r"too few objects.*need 3 test \+ 2 validation \+ at least 1 training"):
        make_split(["a", "b", "c", "d", "e"], val_count=2)
    with pytest.raises(ValueError, match="too few objects"):
        make_split(["cesbon", "nongf1", "songsu", "x"], val_count=1)
    with pytest.raises(ValueError, match=r"test object\(s\) \['nope'\] are not in"):
        make_split(GSA_OBJECTS, test_objects=["nope"])


def test_split_validation_rejects_overlap_and_empty_train():
    with pytest.raises(ValueError, match=r"\['a'\] are in both train and test"):
        Split(("a", "b"), (), ("a",))
    with pytest.raises(ValueError, match="train is empty"):
        Split((), ("a",), ("b",))
    with pytest.raises(ValueError, match="list of object names"):
        Split("ab", (), ())


def test_json_round_trip(tmp_path):
    split = make_split(GSA_OBJECTS, val_count=2, seed=5)
    path = split.save(tmp_path / "run" / "split.json")
    assert Split.load(path) == split
    assert not list(path.parent.glob(".*tmp*"))
    (tmp_path / "bad.json").write_text('{"train": ["a"], "val": []}')
    with pytest.raises(ValueError, match=r"bad.json: missing field\(s\) \['test'\]"):
        Split.load(tmp_path / "bad.json")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="cannot read split JSON"):
        Split.load(tmp_path / "broken.json")
