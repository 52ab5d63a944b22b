"""`graspstate validate`: every kind of problem provoked, all listed at once, exit codes."""

from __future__ import annotations

import io
import shutil

import numpy as np
import pytest

from graspstate.cli import main
from graspstate.data import layout
from graspstate.data.validate import check_case, check_dataset, run_validate
from tests.factories import write_tiny_dataset


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("pristine"), objects=("a", "b"), cases_per_label=2,
                              n_visual=6, image_size=8)


@pytest.fixture
def ds(pristine, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(pristine, root)
    return root


def case(root, obj="a", k=0):
    return sorted(p for p in (root / obj).iterdir() if p.is_dir())[k]


def lines_of(root, **kw):
    out = io.StringIO()
    code = run_validate(root, out=out, **kw)
    return code, out.getvalue().splitlines()


def test_clean_dataset_passes(ds, capsys):
    assert main(["validate", str(ds)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("OK: 12 case(s) checked, 0 error(s)")


def test_extra_npy_files_are_accepted(ds):
    np.save(case(ds) / "tactile_forces.npy", np.zeros((12, 16, 3)))
    np.save(case(ds) / "state_per_visual_frame.npy", np.zeros(6, np.int64))
    assert lines_of(ds)[0] == 0
    (case(ds) / "broken.npy").write_bytes(b"garbage")
    code, lines = lines_of(ds)
    assert code == 1 and any("broken.npy: unreadable extra array" in ln for ln in lines)


# (how to break it, the file the line must name, what the line must say)
BREAKAGES = {
    "malformed name": (lambda r: case(r).rename(r / "a" / "10.3-3-1"), "a/10.3-3-1",
                       "malformed case name '10.3-3-1': expected <width>_<force>_<label>"),
    "unknown label": (lambda r: case(r).rename(r / "a" / "10.3_3_7"), "a/10.3_3_7", "unknown label 7"),
    "missing frame": (lambda r: (case(r) / "visual" / "2.jpg").unlink(), "visual",
                      "frame numbers are not consecutive from 0: missing 2.jpg"),
    "non-numbered frame": (lambda r: shutil.copy(case(r) / "visual" / "0.jpg", case(r) / "visual" / "x.jpg"),
                           "visual/x.jpg", "frame file name is not a frame number: expected <n>.jpg"),
    "count != time list": (lambda r: np.save(case(r) / "tactile" / layout.TACTILE_TIMES, np.arange(5.0)),
                           "tactile/tactile_time_list.npy", "5 time stamps but 12 frames in the folder"),
    "non-monotonic": (lambda r: np.save(case(r) / "visual" / layout.VISUAL_TIMES, np.array([0, 1, 2, 2, 3, 4.0])),
                      "visual/visual_time_list.npy", "time stamps are not strictly increasing (index 2: 2.0 -> 2.0)"),
    "unreadable time list": (lambda r: (case(r) / "visual" / layout.VISUAL_TIMES).write_bytes(b"xx"),
                             "visual/visual_time_list.npy", "unreadable time list"),
    "unreadable image": (lambda r: (case(r) / "visual" / "1.jpg").write_bytes(b"\xff\xd8 truncated"),
                         "visual/1.jpg", "unreadable image"),
    "visual wrong size": (lambda r: layout.write_image(case(r) / "visual" / "3.jpg", np.zeros((9, 8, 3), np.uint8)),
                          "visual/3.jpg", "image is 8x9, expected 8x8"),
    "tactile wrong size": (lambda r: layout.write_image(case(r) / "tactile" / "0.jpg", np.zeros((4, 5, 3), np.uint8)),
                           "tactile/0.jpg", "image is 5x4, expected 4x4"),
    "missing modality": (lambda r: shutil.rmtree(case(r) / "tactile"), "tactile", "missing modality folder"),
    "no frames": (lambda r: [p.unlink() for p in (case(r) / "visual").glob("*.jpg")], "visual",
                  "no frames (<n>.jpg) in the folder"),
    "empty object": (lambda r: (r / "emptyobj").mkdir(), "emptyobj", "empty object: expected case folders"),
    "infinite stamp": (lambda r: np.save(case(r) / "visual" / layout.VISUAL_TIMES, np.array([0, 1, 2, np.inf, 4, 5.0])),
                       "visual/visual_time_list.npy", "time stamp 3 is inf (expected finite numbers; 1 non-finite"),
    "NaN stamp, right index": (lambda r: np.save(case(r) / "tactile" / layout.TACTILE_TIMES,
                                                 np.r_[np.arange(7.0), np.nan, np.arange(8.0, 12.0)]),
                               "tactile/tactile_time_list.npy", "time stamp 7 is nan"),
    "upper-case extension": (lambda r: (case(r) / "visual" / "5.jpg").rename(case(r) / "visual" / "5.JPG"),
                             "visual/5.JPG", "frame file extension must be lower-case .jpg"),
    "grayscale frame": (lambda r: _gray(case(r) / "visual" / "1.jpg"), "visual/1.jpg",
                        "image is grayscale (mode L), expected an RGB colour image"),
}


def _gray(path):
    from PIL import Image

    Image.fromarray(np.full((8, 8), 128, np.uint8), "L").save(path, "JPEG")


@pytest.mark.parametrize("kind", sorted(BREAKAGES))
def test_each_problem_is_reported_with_file_and_expectation(ds, kind):
    breakage, where, message = BREAKAGES[kind]
    breakage(ds)
    code, lines = lines_of(ds)
    assert code == 1
    hits = [ln for ln in lines if message in ln]
    assert hits, f"no line says {message!r}: {lines}"
    assert where in hits[0].split(": ")[0], hits[0]
    assert lines[-1].startswith("INVALID")


def test_every_problem_listed_at_once(ds, capsys):
    for kind in ("missing frame", "count != time list", "tactile wrong size", "empty object", "unknown label"):
        BREAKAGES[kind][0](ds)
    # break a case of the second object too
    (case(ds, "b", 1) / "tactile" / "3.jpg").write_bytes(b"nope")
    assert main(["validate", str(ds)]) == 1
    out = capsys.readouterr().out
    for kind in ("missing frame", "count != time list", "tactile wrong size", "empty object", "unknown label"):
        assert BREAKAGES[kind][2] in out
    assert "b/" in out and "3.jpg: unreadable image" in out
    assert len([ln for ln in out.splitlines() if not ln.startswith(("OK", "INVALID"))]) >= 6


def test_headers_only_misses_truncated_but_catches_non_images(ds):
    good = (case(ds) / "visual" / "1.jpg").read_bytes()
    (case(ds) / "visual" / "1.jpg").write_bytes(good[:-60])  # truncated JPEG: header intact
    assert lines_of(ds, decode=False)[0] == 0
    assert lines_of(ds, decode=True)[0] == 1
    (case(ds) / "visual" / "2.jpg").write_bytes(b"text")
    assert lines_of(ds, decode=False)[0] == 1


def test_missing_time_list_is_a_warning_not_an_error(ds):
    (case(ds) / "visual" / layout.VISUAL_TIMES).unlink()
    code, lines = lines_of(ds)
    assert code == 0
    assert any(ln.startswith("warning: ") and "nominal 30 Hz time stamps will be used" in ln for ln in lines)
    assert "1 warning(s)" in lines[-1]


def test_root_problems(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "missing")]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err == (f"graspstate validate: error: {tmp_path / 'missing'}: dataset root does "
                                         "not exist or is not a folder\n")
    (tmp_path / "empty").mkdir()
    assert main(["validate", str(tmp_path / "empty")]) == 1
    assert "no object folders" in capsys.readouterr().out


def test_csv_variant_cases(tmp_path, real_tactile_root):
    root = tmp_path / "csvset"
    shutil.copytree(real_tactile_root, root)
    assert lines_of(root)[0] == 0  # tactile-only CSV cases are valid without visual/
    src = case(root, "appbox") / "tactile_raw"
    csv = next(src.glob("*.csv"))
    other = case(root, "appbox", 1)
    shutil.copy(csv, other / "tactile_raw" / f"{other.name}.csv")  # the wrong case's rows
    csv.write_text(csv.read_text().replace("time_sec", "time"))
    code, lines = lines_of(root)
    assert code == 1
    assert any(csv.name in ln and "missing column(s) ['time_sec']" in ln for ln in lines)
    assert any(f"{other.name}.csv: case column is" in ln and f"expected '{other.name}'" in ln for ln in lines)
    assert not check_case(other, require_visual=True).ok  # a loader that needs the camera refuses it


def test_check_dataset_collects_case_info(pristine):
    result = check_dataset(pristine)
    assert len(result.cases) == 12 and not result.errors
    c = result.cases[0]
    assert c.visual.count == 6 and c.tactile.count == 12 and c.tactile_source == "jpg"
    assert 29 < c.visual.rate_hz < 31 and 59 < c.tactile.rate_hz < 61 and c.visual.frame_size == (8, 8)


@pytest.mark.parametrize("kind", ["upper-case extension", "grayscale frame", "infinite stamp"])
def test_the_loader_refuses_what_validate_reports(ds, kind):
    breakage, where, message = BREAKAGES[kind]
    breakage(ds)
    with pytest.raises(layout.DataFormatError, match=message.split(" (")[0].replace(".", r"\.")):
        layout.read_case(case(ds))
    if kind == "grayscale frame":  # seen from the header alone too
        assert any(message in ln for ln in lines_of(ds, decode=False)[1])


def _csv_case(tmp_path, real_tactile_root):
    root = tmp_path / "csvset"
    shutil.copytree(real_tactile_root, root)
    return root, next((case(root, "appbox") / "tactile_raw").glob("*.csv"))


def test_csv_nan_cell_is_an_error_naming_line_and_column(tmp_path, real_tactile_root):
    root, csv = _csv_case(tmp_path, real_tactile_root)
    lines = csv.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[3].split(",")
    row[header.index("y_t05")] = "nan"
    lines[3] = ",".join(row)
    csv.write_text("\n".join(lines) + "\n")
    code, out = lines_of(root)
    assert code == 1
    assert any(ln.startswith(str(csv)) and "line 4, column y_t05: nan (expected a finite number" in ln for ln in out)


def test_csv_with_a_latin1_byte_is_one_line_naming_the_file(tmp_path, real_tactile_root, capsys):
    root, csv = _csv_case(tmp_path, real_tactile_root)
    data = csv.read_bytes()
    csv.write_bytes(data.replace(b"appbox", "appbox\xe9".encode("latin-1"), 1))
    code, out = lines_of(root)
    assert code == 1 and any(ln.startswith(str(csv)) and "not UTF-8 text: byte 0xe9 on line 2" in ln for ln in out)
    assert main(["info", str(root)]) == 0  # info counts it as broken instead of a traceback
    assert "Traceback" not in capsys.readouterr().err
