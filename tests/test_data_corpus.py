"""A corpus of broken datasets: each must raise RecordingError naming the file,
the place (line / column / manifest key) and the fault.

The valid base dataset is written here as raw text (independent of
``write_dataset``): one quasi-static test (50 rows, 30 Hz) and one drop test
of two dampers (50 rows, 5 kHz, every channel).  Each case applies one
mutation to the files and states what the error must say.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest

from lsdjax.data import RecordingError, load_dataset

ROWS = 50
QS_RATE = 30.0
DROP_RATE = 5000.0

MANIFEST = """\
format = "lsd-recordings/1"
name = "tiny"
description = "corpus base"

[[tests]]
id = "qs-d1"
kind = "quasi_static"
damper = 1
file = "qs_d1.csv"
speed_m_s = 2.0e-4
sample_rate_hz = 30.0

[[tests]]
id = "drop-c1"
kind = "drop"
condition = 1
drop_height_m = 0.04
file = "drop_c1.csv"
sample_rate_hz = 5000.0
dampers = [1, 2]
"""

DROP_COLUMNS = [
    "time_s",
    "stroke_m_1", "main_force_N_1", "aux_force_N_1",
    "stroke_m_2", "main_force_N_2", "aux_force_N_2",
    "accel_m_s2",
]


def qs_csv(rows: int = ROWS) -> str:
    lines = ["time_s,stroke_m,force_N"]
    for i in range(rows):
        lines.append(f"{i / QS_RATE!r},{1e-3 * i!r},{-100.0 * i - 1.0!r}")
    return "\n".join(lines) + "\n"


def drop_csv(rows: int = ROWS) -> str:
    lines = [",".join(DROP_COLUMNS)]
    for i in range(rows):
        s = 1e-4 * i
        lines.append(",".join(repr(v) for v in (i / DROP_RATE, s, -1e3 * i, 5.0 * i, 2 * s, -2e3 * i, 7.0, -9.81)))
    return "\n".join(lines) + "\n"


def base_files() -> dict[str, bytes]:
    return {
        "manifest.toml": MANIFEST.encode(),
        "qs_d1.csv": qs_csv().encode(),
        "drop_c1.csv": drop_csv().encode(),
    }


def write_files(folder: Path, files: dict[str, bytes | None]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        if data is None:
            continue
        if data == b"<dir>":
            (folder / name).mkdir()
        else:
            (folder / name).write_bytes(data)
    return folder


# ---------------------------------------------------------------- mutations


Files = dict[str, bytes | None]


def text_of(files: Files, name: str) -> str:
    data = files[name]
    assert data is not None
    return data.decode()


def sub_manifest(old: str, new: str) -> Callable[[Files], None]:
    def mut(files: Files) -> None:
        text = text_of(files, "manifest.toml")
        assert old in text, old
        files["manifest.toml"] = text.replace(old, new, 1).encode()

    return mut


def set_cell(file: str, line: int, column: str, value: str) -> Callable[[Files], None]:
    """Replace the cell at 1-based file line ``line`` of ``column``."""

    def mut(files: Files) -> None:
        lines = text_of(files, file).split("\n")
        cols = lines[0].split(",")
        cells = lines[line - 1].split(",")
        cells[cols.index(column)] = value
        lines[line - 1] = ",".join(cells)
        files[file] = "\n".join(lines).encode()

    return mut


def edit_lines(file: str, fn: Callable[[list[str]], list[str]]) -> Callable[[Files], None]:
    def mut(files: Files) -> None:
        lines = text_of(files, file).rstrip("\n").split("\n")
        files[file] = ("\n".join(fn(lines)) + "\n").encode()

    return mut


def rename_column(file: str, old: str, new: str) -> Callable[[Files], None]:
    def fn(lines: list[str]) -> list[str]:
        cols = lines[0].split(",")
        cols[cols.index(old)] = new
        return [",".join(cols)] + lines[1:]

    return edit_lines(file, fn)


def drop_columns(file: str, names: list[str]) -> Callable[[Files], None]:
    def fn(lines: list[str]) -> list[str]:
        cols = lines[0].split(",")
        keep = [j for j, c in enumerate(cols) if c not in names]
        return [",".join(line.split(",")[j] for j in keep) for line in lines]

    return edit_lines(file, fn)


def set_time(file: str, line: int, value: float) -> Callable[[Files], None]:
    return set_cell(file, line, "time_s", repr(value))


def replace_bytes(file: str, data: bytes | None) -> Callable[[Files], None]:
    def mut(files: Files) -> None:
        files[file] = data

    return mut


def reencode(file: str, encoding: str, extra: str = "") -> Callable[[Files], None]:
    def mut(files: Files) -> None:
        files[file] = (text_of(files, file).replace('"corpus base"', f'"corpus base{extra}"')).encode(encoding)

    return mut


def with_extra_column(file: str, name: str, value: str) -> Callable[[Files], None]:
    return edit_lines(file, lambda ls: [ls[0] + "," + name] + [line + "," + value for line in ls[1:]])


# ---------------------------------------------------------------- the corpus

# (case id, mutation, file named, where must contain, what must contain)
M = "manifest.toml"
Q = "qs_d1.csv"
D = "drop_c1.csv"
CASES: list[tuple[str, Callable[[Files], None], str, str, str]] = [
    # -- manifest ----------------------------------------------------------
    ("manifest-missing", replace_bytes(M, None), M, "", "no manifest.toml"),
    ("manifest-is-folder", replace_bytes(M, b"<dir>"), M, "", "folder"),
    ("manifest-latin1", reencode(M, "latin-1", " caf\u00e9"), M, "line 3", "not utf-8"),
    ("manifest-utf16", reencode(M, "utf-16"), M, "line 1", "utf-16"),
    ("manifest-bad-toml", sub_manifest('damper = 1\n', 'damper 1\n'), M, "line 8, column 8", "invalid toml"),
    ("manifest-unclosed-string", sub_manifest('"tiny"', '"tiny'), M, "line 2", "invalid toml"),
    ("format-missing", sub_manifest('format = "lsd-recordings/1"\n', ""), M, "key 'format'", "missing"),
    ("format-v2", sub_manifest("lsd-recordings/1", "lsd-recordings/2"), M, "key 'format'", "unknown format"),
    ("format-case", sub_manifest("lsd-recordings/1", "LSD-recordings/1"), M, "key 'format'", "unknown format"),
    ("format-number", sub_manifest('"lsd-recordings/1"', "1"), M, "key 'format'", "unknown format"),
    ("name-not-string", sub_manifest('name = "tiny"', "name = 5"), M, "key 'name'", "string"),
    ("synthetic-not-bool", sub_manifest('name = "tiny"', 'name = "tiny"\nsynthetic = "yes"'), M,
     "key 'synthetic'", "true or false"),
    ("no-tests", lambda f: f.__setitem__(M, MANIFEST.split("[[tests]]")[0].encode()), M, "[[tests]]", "no [[tests]]"),
    ("tests-not-tables", lambda f: f.__setitem__(M, (MANIFEST.split("[[tests]]")[0] + "tests = 3\n").encode()),
     M, "key 'tests'", "array of tables"),
    ("qs-missing-speed", sub_manifest("speed_m_s = 2.0e-4\n", ""), M, "[[tests]] #1 key 'speed_m_s'", "required key"),
    ("qs-missing-rate", sub_manifest("sample_rate_hz = 30.0\n", ""), M, "[[tests]] #1 key 'sample_rate_hz'",
     "required key"),
    ("qs-missing-damper", sub_manifest("damper = 1\n", ""), M, "[[tests]] #1 key 'damper'", "required key"),
    ("qs-missing-file", sub_manifest('file = "qs_d1.csv"\n', ""), M, "[[tests]] #1 key 'file'", "required key"),
    ("missing-id", sub_manifest('id = "qs-d1"\n', ""), M, "[[tests]] #1 key 'id'", "required key"),
    ("missing-kind", sub_manifest('kind = "quasi_static"\n', ""), M, "[[tests]] #1 key 'kind'", "required key"),
    ("unknown-kind", sub_manifest('"quasi_static"', '"static"'), M, "[[tests]] #1 key 'kind'", "unknown kind"),
    ("drop-missing-dampers", sub_manifest("dampers = [1, 2]\n", ""), M, "[[tests]] #2 key 'dampers'", "required key"),
    ("drop-missing-height", sub_manifest("drop_height_m = 0.04\n", ""), M, "[[tests]] #2 key 'drop_height_m'",
     "required key"),
    ("drop-missing-condition", sub_manifest("condition = 1\n", ""), M, "[[tests]] #2 key 'condition'",
     "required key"),
    ("duplicate-id", sub_manifest('id = "drop-c1"', 'id = "qs-d1"'), M, "[[tests]] #2 key 'id'", "duplicate id"),
    ("empty-id", sub_manifest('id = "qs-d1"', 'id = ""'), M, "[[tests]] #1 key 'id'", "empty"),
    ("damper-zero", sub_manifest("damper = 1", "damper = 0"), M, "[[tests]] #1 key 'damper'", "start at 1"),
    ("damper-string", sub_manifest("damper = 1", 'damper = "1"'), M, "[[tests]] #1 key 'damper'", "integer"),
    ("damper-float", sub_manifest("damper = 1", "damper = 1.0"), M, "[[tests]] #1 key 'damper'", "integer"),
    ("speed-negative", sub_manifest("2.0e-4", "-2.0e-4"), M, "[[tests]] #1 key 'speed_m_s'", "positive"),
    ("speed-string", sub_manifest("2.0e-4", '"fast"'), M, "[[tests]] #1 key 'speed_m_s'", "number"),
    ("rate-zero", sub_manifest("sample_rate_hz = 30.0", "sample_rate_hz = 0"), M,
     "[[tests]] #1 key 'sample_rate_hz'", "positive"),
    ("rate-nan", sub_manifest("sample_rate_hz = 5000.0", "sample_rate_hz = nan"), M,
     "[[tests]] #2 key 'sample_rate_hz'", "finite"),
    ("rate-bool", sub_manifest("sample_rate_hz = 5000.0", "sample_rate_hz = true"), M,
     "[[tests]] #2 key 'sample_rate_hz'", "number"),
    ("height-zero", sub_manifest("drop_height_m = 0.04", "drop_height_m = 0.0"), M,
     "[[tests]] #2 key 'drop_height_m'", "positive"),
    ("condition-bool", sub_manifest("condition = 1", "condition = true"), M, "[[tests]] #2 key 'condition'",
     "integer"),
    ("dampers-empty", sub_manifest("dampers = [1, 2]", "dampers = []"), M, "[[tests]] #2 key 'dampers'",
     "at least one"),
    ("dampers-repeat", sub_manifest("dampers = [1, 2]", "dampers = [1, 1]"), M, "[[tests]] #2 key 'dampers'",
     "twice"),
    ("dampers-zero", sub_manifest("dampers = [1, 2]", "dampers = [0, 1]"), M, "[[tests]] #2 key 'dampers'",
     "start at 1"),
    ("dampers-not-array", sub_manifest("dampers = [1, 2]", "dampers = 2"), M, "[[tests]] #2 key 'dampers'",
     "array"),
    ("file-escapes", sub_manifest('"qs_d1.csv"', '"../qs_d1.csv"'), M, "[[tests]] #1 key 'file'", "inside"),
    ("file-absolute", sub_manifest('"qs_d1.csv"', '"/etc/passwd"'), M, "[[tests]] #1 key 'file'", "inside"),
    ("temperature-negative", sub_manifest("damper = 1\n", "damper = 1\ntemperature_K = -5.0\n"), M,
     "[[tests]] #1 key 'temperature_K'", "positive"),
    ("repeat-float", sub_manifest("damper = 1\n", "damper = 1\nrepeat = 1.5\n"), M, "[[tests]] #1 key 'repeat'",
     "integer"),
    ("notes-number", sub_manifest("damper = 1\n", "damper = 1\nnotes = 3\n"), M, "[[tests]] #1 key 'notes'",
     "string"),
    # -- data files: presence, encoding, shape -----------------------------
    ("data-file-missing", replace_bytes(Q, None), Q, "", "file not found"),
    ("data-file-is-folder", replace_bytes(D, b"<dir>"), D, "", "folder"),
    ("data-file-empty", replace_bytes(Q, b""), Q, "", "empty"),
    ("header-only", replace_bytes(Q, b"time_s,stroke_m,force_N\n"), Q, "line 2", "no data rows"),
    ("one-row", edit_lines(Q, lambda ls: ls[:2]), Q, "line 3", "only one data row"),
    ("csv-latin1", lambda f: f.__setitem__(Q, f[Q].replace(b"force_N", b"force_N\xb0", 1)), Q, "line 1",
     "not utf-8"),
    ("csv-utf16", lambda f: f.__setitem__(Q, f[Q].decode().encode("utf-16")), Q, "line 1", "utf-16"),
    ("blank-line", edit_lines(Q, lambda ls: ls[:10] + [""] + ls[10:]), Q, "line 11", "blank line"),
    ("empty-column-name", edit_lines(Q, lambda ls: [ls[0] + ","] + [x + ",1" for x in ls[1:]]), Q,
     "line 1, column 4", "empty column name"),
    ("missing-column", rename_column(Q, "force_N", "force_kN"), Q, "line 1", "missing column 'force_N'"),
    ("missing-column-case", rename_column(Q, "force_N", "Force_N"), Q, "line 1", "case-sensitive"),
    ("duplicated-column", rename_column(Q, "force_N", "stroke_m"), Q, "line 1, column 'stroke_m'", "duplicated"),
    ("drop-duplicated-column", rename_column(D, "aux_force_N_2", "aux_force_N_1"), D,
     "line 1, column 'aux_force_N_1'", "duplicated"),
    ("too-many-cells", edit_lines(Q, lambda ls: ls[:9] + [ls[9] + ",5"] + ls[10:]), Q, "line 10", "4 cells"),
    ("too-few-cells", edit_lines(Q, lambda ls: ls[:9] + [ls[9].rsplit(",", 1)[0]] + ls[10:]), Q, "line 10",
     "2 cells"),
    ("decimal-comma", set_cell(Q, 12, "stroke_m", "0,5"), Q, "line 12", "4 cells"),
    # -- cells ---------------------------------------------------------------
    ("non-numeric", set_cell(Q, 17, "force_N", "abc"), Q, "line 17, column 'force_N'", "not a number"),
    ("hex-number", set_cell(Q, 17, "force_N", "0x1p3"), Q, "line 17, column 'force_N'", "not a number"),
    ("underscore-number", set_cell(Q, 17, "force_N", "1_000"), Q, "line 17, column 'force_N'", "not a number"),
    ("unit-in-cell", set_cell(D, 30, "main_force_N_2", "-12 N"), D, "line 30, column 'main_force_N_2'",
     "not a number"),
    ("empty-cell", set_cell(Q, 17, "force_N", ""), Q, "line 17, column 'force_N'", "empty cell"),
    ("blank-cell", set_cell(D, 5, "stroke_m_1", "   "), D, "line 5, column 'stroke_m_1'", "empty cell"),
    ("nan-cell", set_cell(Q, 20, "stroke_m", "NaN"), Q, "line 20, column 'stroke_m'", "nan"),
    ("nan-cell-drop", set_cell(D, 44, "accel_m_s2", "nan"), D, "line 44, column 'accel_m_s2'", "nan"),
    ("inf-cell", set_cell(Q, 21, "force_N", "inf"), Q, "line 21, column 'force_N'", "infinity"),
    ("minus-infinity-cell", set_cell(D, 3, "aux_force_N_1", "-Infinity"), D, "line 3, column 'aux_force_N_1'",
     "infinity"),
    ("overflow-cell", set_cell(Q, 22, "force_N", "1e999"), Q, "line 22, column 'force_N'", "too large"),
    # -- time and sample rate -----------------------------------------------
    ("time-repeated", set_time(Q, 30, 27 / QS_RATE), Q, "line 30, column 'time_s'", "strictly increasing"),
    ("time-backwards", set_time(D, 8, 1e-4), D, "line 8, column 'time_s'", "strictly increasing"),
    ("qs-rate-off", sub_manifest("sample_rate_hz = 30.0", "sample_rate_hz = 30.7"), Q, "column 'time_s'", "1 %"),
    ("drop-rate-off", sub_manifest("sample_rate_hz = 5000.0", "sample_rate_hz = 5100.0"), D,
     "line 3, column 'time_s'", "1 %"),
    ("drop-step-jitter", set_time(D, 26, 24.02 / DROP_RATE), D, "line 26, column 'time_s'",
     "1 %"),
    ("drop-gap", edit_lines(D, lambda ls: ls[:20] + ls[21:]), D, "line 21, column 'time_s'", "1 %"),
    # -- drop columns vs dampers ---------------------------------------------
    ("drop-damper-without-columns", sub_manifest("dampers = [1, 2]", "dampers = [1, 2, 3]"), D, "line 1",
     "damper 3"),
    ("drop-column-unlisted-damper", sub_manifest("dampers = [1, 2]", "dampers = [1]"), D,
     "line 1, column 'stroke_m_2'", "not in the manifest"),
    ("drop-no-stroke", drop_columns(D, ["stroke_m_1", "stroke_m_2"]), D, "line 1", "stroke_m_<damper>"),
    ("drop-no-time", drop_columns(D, ["time_s"]), D, "line 1", "missing column 'time_s'"),
    ("drop-leading-zero", rename_column(D, "aux_force_N_2", "aux_force_N_02"), D, "line 1, column 'aux_force_N_02'",
     "leading zeros"),
    ("drop-damper-zero-column", with_extra_column(D, "stroke_m_0", "0.0"), D, "line 1, column 'stroke_m_0'",
     "damper number"),
    # -- physically impossible values ---------------------------------------
    ("stroke-below-limit", set_cell(Q, 33, "stroke_m", "-0.002"), Q, "line 33, column 'stroke_m'",
     "physically impossible"),
    ("drop-stroke-below-limit", set_cell(D, 12, "stroke_m_2", "-1.5e-3"), D, "line 12, column 'stroke_m_2'",
     "physically impossible"),
    ("force-beyond-1MN", set_cell(Q, 40, "force_N", "2.0e6"), Q, "line 40, column 'force_N'", "1 mn"),
    ("main-force-beyond-1MN", set_cell(D, 14, "main_force_N_2", "-1.5e6"), D, "line 14, column 'main_force_N_2'",
     "1 mn"),
    ("aux-force-beyond-1MN", set_cell(D, 49, "aux_force_N_1", "1000000.5"), D, "line 49, column 'aux_force_N_1'",
     "1 mn"),
]


def test_corpus_is_large_enough():
    assert len(CASES) >= 25
    assert len({c[0] for c in CASES}) == len(CASES)


def test_base_dataset_is_valid(tmp_path):
    ds = load_dataset(write_files(tmp_path / "ds", base_files()))
    assert [t.id for t in ds] == ["qs-d1", "drop-c1"]
    assert ds.get("qs-d1").n_samples == ROWS
    assert ds.drops()[0].missing_channels() == ()


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_broken_dataset(tmp_path, case):
    _, mutate, file, where, what = case
    files: Files = dict(base_files())
    mutate(files)
    folder = write_files(tmp_path / "ds", files)
    with pytest.raises(RecordingError) as info:
        load_dataset(folder)
    err = info.value
    msg = str(err)
    assert err.file == file, msg
    assert where in err.where, msg
    assert what.lower() in err.what.lower(), msg
    # The message names the file and the place, and fits one line.
    assert msg.startswith(file), msg
    if where:
        assert where in msg, msg
        assert re.search(r"line \d+|column|key|\[\[tests\]\]", err.where), msg
    assert "\n" not in msg
    assert msg == (f"{err.file}, {err.where}: {err.what}" if err.where else f"{err.file}: {err.what}")


def test_folder_missing(tmp_path):
    with pytest.raises(RecordingError) as info:
        load_dataset(tmp_path / "nope")
    assert "no such folder" in str(info.value)
    assert "nope" in str(info.value)


def test_folder_is_a_file(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(RecordingError, match="is not a folder"):
        load_dataset(f)
