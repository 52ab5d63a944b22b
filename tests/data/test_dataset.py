"""GSAWindowDataset: shapes, alignment with windows.py, normalisation, offsets, broken cases, CSV."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
import torch

from graspstate.data import layout
from graspstate.data.dataset import AugmentedWindows, GSAWindowDataset, VisualAugment, build_datasets
from graspstate.data.layout import DataFormatError, read_case
from graspstate.data.normalize import ChannelStats
from graspstate.data.sources import resize_frame
from graspstate.data.splits import make_split
from graspstate.data.windows import WindowSpec, case_windows
from tests.factories import DEFAULT_OBJECTS, write_tiny_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("tiny"), cases_per_label=1, n_visual=12, image_size=32)


@pytest.fixture
def small_copy(tmp_path):
    """A private 2-object dataset a test may break."""
    return write_tiny_dataset(tmp_path / "ds", objects=("a", "b"), cases_per_label=1, n_visual=10, image_size=16)


def test_shapes_dtype_labels(tiny):
    ds = GSAWindowDataset(tiny, ["appbox"], WindowSpec(5, 1), image_size=24)
    assert len(ds) == 3 * 7 and ds.report.skipped_windows == 0
    visual, tactile, label = ds[0]
    assert visual.shape == (3, 5, 24, 24) and tactile.shape == (3, 10, 4, 4)
    assert visual.dtype == torch.float32 and tactile.dtype == torch.float32 and isinstance(label, int)
    assert ds.labels.dtype == np.int64 and ds.class_counts().tolist() == [7, 7, 7]
    assert 0 <= visual.min() and visual.max() <= 1  # no stats: plain [0, 1]
    with pytest.raises(IndexError):
        ds[len(ds)]


@pytest.mark.parametrize("length,interval", [(3, 1), (4, 2), (3, 3)])
def test_window_frames_are_the_aligned_frames(tiny, length, interval):
    """Every window holds exactly the frames windows.case_windows names, in order."""
    ds = GSAWindowDataset(tiny, ["baisui"], WindowSpec(length, interval, "frame-step"), image_size=32)
    rec = read_case(tiny / "baisui" / ds.case_keys[0].split("/")[1])
    found = case_windows(rec.visual_times, rec.tactile_times, WindowSpec(length, interval, "frame-step"))
    k0 = np.flatnonzero(ds.window_case == 0)
    assert len(k0) == len(found) == 12 - length * interval
    for w, k in enumerate(k0):
        visual, tactile, _ = ds[int(k)]
        expected_v = rec.visual[found.visual[w]].transpose(3, 0, 1, 2) / 255.0
        expected_t = rec.tactile[found.tactile[w]].transpose(3, 0, 1, 2) / 255.0
        assert np.allclose(visual.numpy(), expected_v, atol=1e-6)
        assert np.allclose(tactile.numpy(), expected_t, atol=1e-6)
    assert ds.window_start[k0].tolist() == found.starts.tolist()


def test_reference_frame_leads_every_window_with_the_frame_at_the_start_offset(tiny):
    """WindowSpec.reference: m + 1 visual frames, the first the case's frame at its start offset;
    the same windows (starts, tactile frames) as without it."""
    spec = WindowSpec(3, 1, reference=True)
    assert spec.visual_length == 4 and WindowSpec.from_dict(spec.to_dict()) == spec
    ds = GSAWindowDataset(tiny, ["appbox"], spec, 32, start_offsets={"appbox": 2})
    plain = GSAWindowDataset(tiny, ["appbox"], WindowSpec(3, 1), 32, start_offsets={"appbox": 2})
    assert len(ds) == len(plain) and ds.window_start.tolist() == plain.window_start.tolist()
    rec = read_case(tiny / "appbox" / ds.case_keys[0].split("/")[1])
    for k in np.flatnonzero(ds.window_case == 0)[[0, -1]]:
        visual, tactile, _ = ds[int(k)]
        start = int(ds.window_start[k])
        frames = rec.visual[[2, start, start + 1, start + 2]].transpose(3, 0, 1, 2) / 255.0
        assert visual.shape == (3, 4, 32, 32) and np.allclose(visual.numpy(), frames, atol=1e-6)
        assert torch.equal(tactile, plain[int(k)][1])
    with pytest.raises(ValueError, match="reference must be true or false"):
        WindowSpec(3, 1, reference="yes")


def test_resize_to_image_size(tiny):
    ds = GSAWindowDataset(tiny, ["appbox"], WindowSpec(3, 1), image_size=16)
    rec = read_case(tiny / "appbox" / ds.case_keys[0].split("/")[1])
    visual, _, _ = ds[0]
    expected = np.stack([resize_frame(f, 16) for f in rec.visual[:3]]).transpose(3, 0, 1, 2) / 255.0
    assert np.allclose(visual.numpy(), expected, atol=1e-6)


def test_start_offsets_per_object(tiny):
    ds = GSAWindowDataset(tiny, ["appbox", "baisui"], WindowSpec(5, 1), 16, start_offsets={"appbox": 4})
    per_object = {o: int(sum(ds.window_case == i for i, k in enumerate(ds.case_keys) if k.startswith(o)).sum())
                  for o in ("appbox", "baisui")}
    assert per_object == {"appbox": 3 * 3, "baisui": 3 * 7}
    assert ds.window_start.min() == 0 and ds.window_start[ds.window_case == 0].min() == 4


def test_stats_normalise(tiny):
    ds = GSAWindowDataset(tiny, ["appbox"], WindowSpec(5, 1), 16)
    stats = ds.compute_stats()
    ds.set_stats(stats)
    visual = torch.stack([ds[k][0] for k in range(len(ds))])
    tactile = torch.stack([ds[k][1] for k in range(len(ds))])
    # windows overlap, so not exactly 0/1, but close to standardised per channel
    assert visual.mean(dim=(0, 2, 3, 4)).abs().max() < 0.2
    assert (visual.std(dim=(0, 2, 3, 4)) - 1).abs().max() < 0.2
    assert tactile.mean(dim=(0, 2, 3, 4)).abs().max() < 0.3


def test_build_datasets_uses_training_statistics(tiny, tmp_path):
    split = make_split(DEFAULT_OBJECTS, val_count=1, seed=0)
    train, val, test, stats = build_datasets(tiny, split, WindowSpec(5, 1), 16, cache_dir=tmp_path / "cache", progress=False)
    assert set(k.split("/")[0] for k in test.case_keys) == {"cesbon", "nongf1", "songsu"}
    assert not set(k.split("/")[0] for k in train.case_keys + val.case_keys) & set(split.test)
    assert stats == GSAWindowDataset(tiny, split.train, WindowSpec(5, 1), 16).compute_stats()
    assert train.stats == val.stats == test.stats == stats
    given = ChannelStats.identity()
    *_, kept = build_datasets(tiny, split, WindowSpec(5, 1), 16, stats=given)
    assert kept is given


def test_jpg_and_cache_serve_identical_windows(tiny, tmp_path):
    jpg = GSAWindowDataset(tiny, ["songsu"], WindowSpec(4, 2), 20)
    cached = GSAWindowDataset(tiny, ["songsu"], WindowSpec(4, 2), 20, cache_dir=tmp_path / "c")
    assert cached.report.built_cache_entries == 3 and len(jpg) == len(cached)
    for k in range(len(jpg)):
        a, b = jpg[k], cached[k]
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) and a[2] == b[2]
    assert jpg.compute_stats() == cached.compute_stats()


def break_case(root, problem):
    case = sorted((root / "a").iterdir())[0]
    if problem == "gap":
        (case / "visual" / "3.jpg").unlink()
    elif problem == "unreadable":
        (case / "tactile" / "2.jpg").write_bytes(b"not a jpeg")
    elif problem == "times":
        np.save(case / "visual" / layout.VISUAL_TIMES, np.arange(5.0))
    elif problem == "name":
        case.rename(case.with_name("bad-name"))
    return case


@pytest.mark.parametrize("problem,message", [
    ("gap", "frame numbers are not consecutive from 0: missing 3.jpg"),
    ("unreadable", "unreadable image"),
    ("times", "5 time stamps but 10 frames"),
    ("name", "malformed case name 'bad-name'"),
])
@pytest.mark.parametrize("cached", [False, True])
def test_broken_case_refused_or_skipped_and_counted(small_copy, tmp_path, problem, message, cached):
    case = break_case(small_copy, problem)
    cache = tmp_path / "cache" if cached else None
    with pytest.raises(DataFormatError, match=message) as err:
        GSAWindowDataset(small_copy, spec=WindowSpec(3, 1), image_size=8, cache_dir=cache)
    assert case.name in str(err.value) or "bad-name" in str(err.value)
    ds = GSAWindowDataset(small_copy, spec=WindowSpec(3, 1), image_size=8, cache_dir=cache, skip_broken=True)
    assert len(ds.report.skipped_cases) == 1 and message in ds.report.skipped_cases[0][1]
    assert ds.report.cases == 5 and len(ds) == 5 * 7
    assert "1 broken case(s) skipped" in ds.report.summary()


def test_short_tactile_windows_skipped_and_counted(small_copy):
    case = sorted((small_copy / "b").iterdir())[0]
    times = np.load(case / "tactile" / layout.TACTILE_TIMES)
    np.save(case / "tactile" / layout.TACTILE_TIMES, times + 1000.0)  # tactile starts 1 s late
    ds = GSAWindowDataset(small_copy, ["b"], WindowSpec(3, 1), 8)
    assert ds.report.skipped_windows == 7 and len(ds) == 2 * 7


def test_missing_time_lists_reported(small_copy):
    case = sorted((small_copy / "a").iterdir())[0]
    (case / "visual" / layout.VISUAL_TIMES).unlink()
    with pytest.warns(UserWarning, match="nominal 30 Hz camera / 60 Hz tactile"):
        ds = GSAWindowDataset(small_copy, ["a"], WindowSpec(3, 1), 8)
    assert ds.report.nominal_time_cases == [f"a/{case.name}"] and len(ds) == 3 * 7


def write_csv_like_jpgs(case, out, transform=lambda v: v):
    """The case's tactile frames as a raw-tactile CSV (values = pixel/255, CRLF like the real files)."""
    rec = read_case(case)
    values = transform(rec.tactile.astype(np.float64) / 255.0)  # [N, 4, 4, 3]
    out.parent.mkdir(parents=True, exist_ok=True)
    name = layout.CaseName.parse(case.name)
    rows = [",".join(layout.CSV_META_COLUMNS + layout.CSV_TAXEL_COLUMNS)]
    for i, (t, frame) in enumerate(zip(rec.tactile_times, values)):
        taxels = frame.transpose(2, 0, 1).reshape(-1)  # x_t00..x_t15, y_..., z_...
        rows.append(",".join([case.parent.name, case.name, str(name.width), str(name.force), str(name.label), str(i),
                              repr(float(t))] + [repr(float(v)) for v in taxels]))
    out.write_text("\r\n".join(rows) + "\r\n")


def test_tactile_csv_replaces_tactile_jpgs(small_copy, tmp_path):
    """A CSV tree as the tactile source; the JPG tactile folder is not read."""
    csv_root = tmp_path / "csv"
    for case in sorted((small_copy / "a").iterdir()):
        write_csv_like_jpgs(case, layout.case_csv_path(case, csv_root))
        via_csv = read_case(case, tactile_csv=layout.case_csv_path(case, csv_root))
        assert np.array_equal(via_csv.tactile, read_case(case).tactile)  # the reader's CSV path round-trips
        shutil.rmtree(case / "tactile")
    with pytest.raises(DataFormatError, match="missing modality folder"):
        GSAWindowDataset(small_copy, ["a"], WindowSpec(3, 1), 8)
    from_csv = GSAWindowDataset(small_copy, ["a"], WindowSpec(3, 1), 8, tactile_csv=csv_root)
    cached = GSAWindowDataset(small_copy, ["a"], WindowSpec(3, 1), 8, tactile_csv=csv_root, cache_dir=tmp_path / "c")
    assert len(from_csv) == len(cached) == 3 * 7
    for k in (0, 5, 20):
        assert torch.equal(from_csv[k][1], cached[k][1])
    with pytest.raises(DataFormatError, match="missing raw-tactile CSV"):
        GSAWindowDataset(small_copy, ["b"], WindowSpec(3, 1), 8, tactile_csv=csv_root)


@pytest.mark.parametrize("cached", [False, True])
def test_csv_inside_case_used_only_when_asked_or_without_jpgs(small_copy, tmp_path, cached):
    cases = sorted((small_copy / "a").iterdir())
    for case in cases:
        write_csv_like_jpgs(case, layout.case_csv_path(case), transform=lambda v: 1.0 - v)  # inverted values
    cache = tmp_path / "c" if cached else None

    def first_tactile(**kw):
        return GSAWindowDataset(small_copy, ["a"], WindowSpec(3, 1), 8, cache_dir=cache, **kw)[0][1]

    jpg_values = first_tactile()
    csv_values = first_tactile(tactile_csv=small_copy)
    assert torch.allclose(csv_values, 1.0 - jpg_values, atol=1 / 255 + 1e-6)
    shutil.rmtree(cases[0] / "tactile")  # no JPGs left: the case's own CSV is the source
    assert torch.equal(first_tactile(), csv_values)


def test_empty_object_list_gives_empty_dataset(tiny):
    ds = GSAWindowDataset(tiny, [], WindowSpec(5, 1), 8)
    assert len(ds) == 0 and ds.labels.shape == (0,)
    with pytest.raises(ValueError, match="no cases loaded"):
        ds.compute_stats()
    with pytest.raises(ValueError, match="image_size"):
        GSAWindowDataset(tiny, [], WindowSpec(5, 1), 0)


def test_visual_augment_is_one_draw_per_window_and_leaves_tactile_alone(tiny):
    ds = GSAWindowDataset(tiny, ["appbox"], WindowSpec(5, 1), image_size=24)
    aug = AugmentedWindows(ds, VisualAugment(shift=0.0, channel_shuffle=0.0), seed=3, labels=ds.labels)
    visual, tactile, label = ds[4]
    jittered, tactile_out, label_out = aug[4]
    assert torch.equal(tactile_out, tactile) and label_out == label
    assert not torch.allclose(jittered, visual)
    # colour jitter: one gain and offset per channel, the same for every frame of the window
    for c in range(3):
        x, y = visual[c].flatten().double(), jittered[c].flatten().double()
        gain = torch.cov(torch.stack([x, y]))[0, 1] / x.var()
        np.testing.assert_allclose(y.numpy(), (gain * x + (y.mean() - gain * x.mean())).numpy(), atol=1e-5)
    # a shift moves every frame by the same pixels, so the motion between frames is kept
    still = torch.rand(3, 1, 24, 24).expand(3, 5, 24, 24).contiguous()
    moved = VisualAugment(shift=0.2).apply(still, np.random.default_rng(7))
    assert all(torch.equal(moved[:, k], moved[:, 0]) for k in range(5))
    assert not torch.equal(moved, still)


def test_visual_augment_turns_and_zooms_about_the_centre():
    from graspstate.data.dataset import _turn_frames
    frames = torch.rand(3, 2, 8, 8)
    assert torch.allclose(_turn_frames(frames, 0.0, 1.0), frames, atol=1e-6)
    # a quarter turn counter-clockwise is rot90 on the image plane
    assert torch.allclose(_turn_frames(frames, math.pi / 2, 1.0), torch.rot90(frames, 1, dims=(2, 3)), atol=1e-5)
    # zooming in by 2 shows the centre half of the frame, the object grown to twice its size
    spot = torch.zeros(1, 1, 8, 8)
    spot[..., 3:5, 3:5] = 1.0
    assert _turn_frames(spot, 0.0, 2.0)[0, 0, 2:6, 2:6].min() > 0.5 and _turn_frames(spot, 0.0, 2.0).sum() > 3 * spot.sum()
    # the turn is drawn after the other draws: the same window turned, the frames turned alike
    still = torch.rand(3, 1, 24, 24).expand(3, 5, 24, 24).contiguous()
    rng = np.random.default_rng(5)
    plain = VisualAugment().apply(still, rng)
    angle, scale = rng.uniform(-0.2, 0.2) * math.pi / 2, rng.uniform(0.9, 1.1)
    turned = VisualAugment(rotate=0.2, zoom=0.1).apply(still, np.random.default_rng(5))
    assert torch.allclose(turned, _turn_frames(plain, angle, scale)) and not torch.allclose(turned, plain)
    assert all(torch.allclose(turned[:, k], turned[:, 0]) for k in range(5))
    empty = torch.zeros(3, 5, 0, 0)  # a tactile-only model's visual tensors
    assert VisualAugment(rotate=0.2).apply(empty, np.random.default_rng(0)).shape == empty.shape
    with pytest.raises(ValueError, match="VisualAugment.rotate"):
        VisualAugment(rotate=2.0)


def test_visual_augment_is_seeded_per_epoch_and_validated(tiny):
    ds = GSAWindowDataset(tiny, ["appbox"], WindowSpec(5, 1), image_size=24)
    aug = AugmentedWindows(ds, VisualAugment(), seed=3, labels=ds.labels)
    first = aug[2][0]
    assert torch.equal(aug[2][0], first)  # the same (seed, epoch, window): the same draw
    aug.set_epoch(1)
    assert not torch.equal(aug[2][0], first)
    assert len(aug) == len(ds) and aug.labels.tolist() == ds.labels.tolist()
    with pytest.raises(ValueError, match="VisualAugment.shift"):
        VisualAugment(shift=1.5)
    with pytest.raises(ValueError, match="labels"):
        AugmentedWindows(ds, VisualAugment(), seed=0, labels=ds.labels[:3])


class _ScaledRedraw:
    """A stand-in for sim.sensors.PadRedraw: pixels = the forces' normal axis x 10 on every channel,
    plus the rng's first draw, so a test sees which frames, history and rng it was given."""

    def __init__(self, share: float, history_frames: int = 3):
        self.share, self.history_frames, self.calls = share, history_frames, []

    def render(self, forces, times_ms, rng, keep=None):
        self.calls.append((len(forces), float(times_ms[0])))
        px = np.clip(10 * np.asarray(forces)[..., 2:3] + rng.integers(0, 5), 0, 255)
        px = np.repeat(px, 3, axis=-1).astype(np.uint8)
        return px if keep is None else px[keep]


def _with_forces(root, objects=("a", "b")):
    """Give every case a tactile_forces.npy (normal force = tactile frame index / 10)."""
    for obj in objects:
        for case in (root / obj).iterdir():
            n = len(list((case / layout.TACTILE_DIR).glob("*.jpg")))
            forces = np.zeros((n, 4, 4, 3), np.float32)
            forces[..., 2] = (np.arange(n) / 10.0)[:, None, None]
            np.save(case / "tactile_forces.npy", forces)
    return root


def test_tactile_redraw_reencodes_a_share_of_windows_from_the_true_forces(small_copy, tmp_path):
    from torch.utils.data import Subset

    root = _with_forces(small_copy)
    for cache in (None, tmp_path / "cache"):
        ds = GSAWindowDataset(root, ["a"], WindowSpec(5, 1), image_size=16, cache_dir=cache)
        redraw = _ScaledRedraw(share=1.0)
        aug = AugmentedWindows(ds, None, seed=3, labels=ds.labels, tactile=redraw)
        for k in range(len(ds)):
            visual, tactile, label = aug[k]
            base_visual, base_tactile, base_label = ds[k]
            assert torch.equal(visual, base_visual) and label == base_label  # no visual augment: untouched
            idx = ds._tidx[k]
            # frame i of a case has normal force i / 10: the redraw's pixel is i (+ the rng's draw)
            values = np.round(255 * tactile[2, :, 0, 0].numpy())  # without stats: pixels / 255
            offset = values - idx
            assert np.all(offset == offset[0]) and 0 <= offset[0] < 5
            rendered, _ = redraw.calls[-1]
            assert rendered == idx.max() + 1 - max(0, idx.min() - 3)  # the window and up to 3 frames before it
        assert torch.equal(aug[2][1], aug[2][1])  # seeded per (seed, epoch, window)
    # share 0: nothing redrawn; a Subset of the dataset works; the visual draws do not depend on it
    ds = GSAWindowDataset(root, ["a"], WindowSpec(5, 1), image_size=16)
    none = AugmentedWindows(ds, None, seed=3, labels=ds.labels, tactile=_ScaledRedraw(0.0))
    assert all(torch.equal(none[k][1], ds[k][1]) for k in range(len(ds)))
    sub = Subset(ds, [4, 1])
    aug = AugmentedWindows(sub, VisualAugment(), seed=3, labels=ds.labels[[4, 1]], tactile=_ScaledRedraw(1.0))
    plain = AugmentedWindows(sub, VisualAugment(), seed=3, labels=ds.labels[[4, 1]])
    assert torch.equal(aug[0][0], plain[0][0]) and not torch.equal(aug[0][1], plain[0][1])
    assert np.all(np.round(255 * aug[0][1][2, :, 0, 0].numpy()) - ds._tidx[4] < 5)


def test_tactile_redraw_of_a_case_without_true_forces_names_the_file(small_copy):
    ds = GSAWindowDataset(small_copy, ["a"], WindowSpec(5, 1), image_size=16)
    aug = AugmentedWindows(ds, None, seed=0, labels=ds.labels, tactile=_ScaledRedraw(1.0))
    with pytest.raises(DataFormatError, match=r"tactile_forces\.npy.*graspstate simulate"):
        aug[0]
    case = ds.sources[0].ref.path
    np.save(case / "tactile_forces.npy", np.zeros((3, 4, 4, 3), np.float32))
    ds = GSAWindowDataset(small_copy, ["a"], WindowSpec(5, 1), image_size=16)
    with pytest.raises(DataFormatError, match=r"shape \(3, 4, 4, 3\), expected \(\d+, 4, 4, 3\)"):
        AugmentedWindows(ds, None, seed=0, labels=ds.labels, tactile=_ScaledRedraw(1.0))[0]
    with pytest.raises(TypeError, match="GSAWindowDataset"):
        AugmentedWindows(torch.utils.data.TensorDataset(torch.zeros(2, 1), torch.zeros(2)), None, 0,
                         np.zeros(2), tactile=_ScaledRedraw(1.0))
