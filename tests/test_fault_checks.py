"""The checks of benchmarks/fault_injection.py can fail: half-written files, half cases, changed data."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

_SPEC = importlib.util.spec_from_file_location(
    "fault_injection", Path(__file__).resolve().parents[1] / "benchmarks" / "fault_injection.py")
fi = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(fi)


def test_truncated_outputs_do_not_load(tmp_path):
    from safetensors.torch import save_file

    (tmp_path / "a.json").write_text('{"k": [1, 2')
    np.save(tmp_path / "b.npy", np.arange(100.0))
    (tmp_path / "b.npy").write_bytes((tmp_path / "b.npy").read_bytes()[:-40])
    save_file({"w": torch.ones(64)}, str(tmp_path / "c.safetensors"))
    (tmp_path / "c.safetensors").write_bytes((tmp_path / "c.safetensors").read_bytes()[:-16])
    (tmp_path / "d.csv").write_text("a,b\n1,2\n3\n")
    for name in ("a.json", "b.npy", "c.safetensors", "d.csv"):
        with pytest.raises(Exception):
            fi.load(tmp_path / name)


def test_hidden_temporaries_are_not_visible_and_half_cases_are_found(tmp_path):
    (tmp_path / "obj" / ".tmp-case-1-ab").mkdir(parents=True)
    (tmp_path / "obj" / ".tmp-case-1-ab" / "x.npy").write_bytes(b"half")
    (tmp_path / "obj" / "10_3_1" / "visual").mkdir(parents=True)
    (tmp_path / "manifest.json").write_text("{}")
    assert [p.name for p in fi.visible_files(tmp_path)] == ["manifest.json"]
    assert fi.half_case_folders(tmp_path) == [str(tmp_path / "obj" / "10_3_1")]


def test_same_compares_tensors_exactly_and_skips_timing_fields():
    assert fi.same({"loss": 0.5, "seconds": 1.0}, {"loss": 0.5, "seconds": 9.0}, "m.json")
    assert not fi.same({"loss": 0.5}, {"loss": 0.50001}, "m.json")
    assert fi.same(np.array([1.0, np.nan]), np.array([1.0, np.nan]), "t.npy")
    assert not fi.same(np.array([1.0, 2.0]), np.array([1.0, 2.0 + 1e-12]), "t.npy")
    assert not fi.same({"w": torch.zeros(3)}, {"w": torch.tensor([0.0, 0.0, 1e-30])}, "m.safetensors")
    assert fi.same([["epoch", "seconds"], ["1", "3.2"]], [["epoch", "seconds"], ["1", "4.0"]], "metrics.csv")
    assert json.loads("[]") == []
