"""The packed cache: built once, reused, rebuilt when the source changes, written atomically."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import torch

from graspstate.data import cache as cache_mod
from graspstate.data.cache import entry_dir, open_cached
from graspstate.data.dataset import GSAWindowDataset
from graspstate.data.layout import list_cases, write_image
from graspstate.data.windows import WindowSpec
from tests.factories import write_tiny_dataset


@pytest.fixture
def ds_root(tmp_path):
    return write_tiny_dataset(tmp_path / "ds", objects=("a",), cases_per_label=1, n_visual=10, image_size=16)


def test_entry_is_packed_uint8_memmap(ds_root, tmp_path):
    ref = list_cases(ds_root)[0]
    case, built = open_cached(ref, tmp_path / "c", 12)
    assert built
    visual, tactile = case.all_frames()
    assert isinstance(visual, np.memmap) and visual.dtype == np.uint8 and visual.shape == (3, 10, 12, 12)
    assert tactile.shape == (3, 20, 4, 4)
    meta = (entry_dir(tmp_path / "c", ref, 12) / "meta.json").read_text()
    assert '"image_size": 12' in meta


def test_reused_then_rebuilt_when_source_changes(ds_root, tmp_path):
    ref = list_cases(ds_root)[0]
    cache = tmp_path / "c"
    assert open_cached(ref, cache, 12)[1] is True
    assert open_cached(ref, cache, 12)[1] is False  # unchanged source: served as is
    assert open_cached(ref, cache, 8)[1] is True  # another image size is another entry
    frame = ref.path / "visual" / "4.jpg"
    write_image(frame, np.full((16, 16, 3), 255, np.uint8))
    st = os.stat(frame)
    os.utime(frame, ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))
    case, built = open_cached(ref, cache, 12)
    assert built and case.visual(np.array([4])).min() > 240  # the new content is served
    write_image(ref.path / "visual" / "10.jpg", np.zeros((16, 16, 3), np.uint8))  # a frame added
    np.save(ref.path / "visual" / "visual_time_list.npy", np.arange(11) * 33.3 + case.visual_times[0])
    case, built = open_cached(ref, cache, 12)
    assert built and len(case.visual_times) == 11


def test_killed_build_leaves_no_entry(ds_root, tmp_path, monkeypatch):
    ref = list_cases(ds_root)[0]
    cache = tmp_path / "c"
    real_save = np.save
    calls = {"n": 0}

    def dying_save(path, arr, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        real_save(path, arr, *a, **k)

    monkeypatch.setattr(cache_mod.np, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        open_cached(ref, cache, 12)
    monkeypatch.setattr(cache_mod.np, "save", real_save)
    assert not entry_dir(cache, ref, 12).exists()
    assert not [p for p in cache.iterdir() if p.name.startswith(".tmp-")]
    assert open_cached(ref, cache, 12)[1] is True


def test_corrupt_meta_triggers_rebuild(ds_root, tmp_path):
    ref = list_cases(ds_root)[0]
    open_cached(ref, tmp_path / "c", 12)
    (entry_dir(tmp_path / "c", ref, 12) / "meta.json").write_text("{")
    assert open_cached(ref, tmp_path / "c", 12)[1] is True


def test_cached_dataset_pickles_for_workers(ds_root, tmp_path):
    ds = GSAWindowDataset(ds_root, spec=WindowSpec(3, 1), image_size=8, cache_dir=tmp_path / "c")
    ds[0]  # opens the memory maps
    clone = pickle.loads(pickle.dumps(ds))
    for k in (0, len(ds) - 1):
        assert torch.equal(clone[k][0], ds[k][0]) and clone[k][2] == ds[k][2]
    again = GSAWindowDataset(ds_root, spec=WindowSpec(3, 1), image_size=8, cache_dir=tmp_path / "c")
    assert again.report.built_cache_entries == 0


def _open_and_read(args):
    ref, cache, size = args
    case, built = open_cached(ref, cache, size)
    visual, _ = case.all_frames()
    return built, int(np.asarray(visual).sum())


def test_concurrent_builders_build_once_and_agree(ds_root, tmp_path):
    """Two processes asking for the same missing entry: one builds, both read the same arrays."""
    import multiprocessing as mp

    ref = list_cases(ds_root)[0]
    with mp.get_context("spawn").Pool(2) as pool:
        results = pool.map(_open_and_read, [(ref, tmp_path / "c", 12)] * 4)
    assert sum(built for built, _ in results) == 1
    assert len({total for _, total in results}) == 1
