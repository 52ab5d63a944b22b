"""Splits by object: test objects never seen in training, validation drawn from training objects.

The reference selects its model on the test set; here the model is selected on a validation split
drawn from the training objects only, and the chosen split is written next to every run.
"""

from __future__ import annotations

import os
import random
from dataclasses import asdict, dataclass, field
from pathlib import Path

from graspstate.data.jsonio import read_json_object, write_json

REFERENCE_TEST_OBJECTS: tuple[str, ...] = ("cesbon", "nongf1", "songsu")
DEFAULT_TEST_COUNT = 3
DEFAULT_VAL_COUNT = 2


@dataclass(frozen=True)
class Split:
    """Object names per split; disjoint and each non-empty (validated)."""

    train: tuple[str, ...]
    val: tuple[str, ...]
    test: tuple[str, ...]
    seed: int | None = None
    note: str = field(default="", compare=False)  # how the test objects were chosen

    def __post_init__(self) -> None:
        for name in ("train", "val", "test"):
            value = getattr(self, name)
            if isinstance(value, str) or not all(isinstance(o, str) for o in value):
                raise ValueError(f"Split.{name} must be a list of object names, got {value!r}")
            object.__setattr__(self, name, tuple(value))
        if not self.train:
            raise ValueError("Split.train is empty: at least one training object is needed")
        for a, b in (("train", "val"), ("train", "test"), ("val", "test")):
            both = sorted(set(getattr(self, a)) & set(getattr(self, b)))
            if both:
                raise ValueError(f"object(s) {both} are in both {a} and {b}: splits must not share objects")

    @property
    def objects(self) -> tuple[str, ...]:
        return self.train + self.val + self.test

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, data: dict, where: str = "split") -> "Split":
        missing = [k for k in ("train", "val", "test") if k not in data]
        if missing:
            raise ValueError(f"{where}: missing field(s) {missing}; expected train, val, test lists")
        unknown = set(data) - {"train", "val", "test", "seed", "note"}
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}")
        return cls(**data)

    def save(self, path: os.PathLike | str) -> Path:
        """Write as JSON (to a temporary name, then renamed)."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: os.PathLike | str) -> "Split":
        return cls.from_dict(read_json_object(path, "split"), str(path))


def make_split(
    objects: list[str] | tuple[str, ...],
    test_objects: list[str] | tuple[str, ...] | None = None,
    val_count: int = DEFAULT_VAL_COUNT,
    seed: int = 0,
    test_count: int = DEFAULT_TEST_COUNT,
) -> Split:
    """Split ``objects`` into train/val/test by object.

    Test: ``test_objects`` if given; else the reference's cesbon, nongf1, songsu when all are
    present; else a seeded choice of ``test_count``. Validation: ``val_count`` objects drawn
    (seeded) from the remaining training objects only. At least one training object must remain.
    """
    objects = sorted(set(objects))
    if val_count < 0 or test_count < 1:
        raise ValueError(f"val_count must be >= 0 and test_count >= 1, got {val_count}, {test_count}")
    rng = random.Random(seed)
    if test_objects is not None:
        test = sorted(set(test_objects))
        unknown = sorted(set(test) - set(objects))
        if unknown:
            raise ValueError(f"test object(s) {unknown} are not in the dataset's objects {objects}")
        note = "named test objects"
    elif set(REFERENCE_TEST_OBJECTS) <= set(objects):
        test, note = sorted(REFERENCE_TEST_OBJECTS), "reference test objects"
    else:
        if len(objects) < test_count + val_count + 1:
            raise ValueError(_too_few(objects, test_count, val_count))
        test, note = sorted(rng.sample(objects, test_count)), f"seeded choice of {test_count} (seed {seed})"
    rest = [o for o in objects if o not in test]
    if len(rest) < val_count + 1:
        raise ValueError(_too_few(objects, len(test), val_count))
    val = sorted(rng.sample(rest, val_count))
    train = [o for o in rest if o not in val]
    return Split(tuple(train), tuple(val), tuple(test), seed=seed, note=note)


def _too_few(objects: list[str], n_test: int, n_val: int) -> str:
    return (
        f"too few objects for a split: have {len(objects)} ({objects}), need {n_test} test + "
        f"{n_val} validation + at least 1 training object"
    )
