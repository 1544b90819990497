"""load_dataset on valid input: what it accepts, what it hands upward."""

from __future__ import annotations

import ast
import dataclasses
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lsdjax.data as data
from lsdjax.data import (
    Dataset,
    DropTest,
    QuasiStaticTest,
    RecordingError,
    load_dataset,
    load_truth,
)

SRC = Path(data.__file__).parent

# The manifest of DATA_FORMAT.md, verbatim (with its comments).
SPEC_MANIFEST = """\
format = "lsd-recordings/1"
name = "my-campaign"
description = "free text"

[[tests]]
id = "qs-d1"              # unique in the dataset
kind = "quasi_static"      # constant-speed compression/extension on a test machine
damper = 1                 # damper number, 1..N
file = "qs_d1.csv"
speed_m_s = 2.0e-4         # nominal piston speed of the machine
sample_rate_hz = 30.0

[[tests]]
id = "drop-c1"
kind = "drop"              # free drop of the vehicle from rest, footpads above ground
condition = 1              # landing-condition label
drop_height_m = 0.04       # footpad-to-ground gap at release (t = 0)
file = "drop_c1.csv"
sample_rate_hz = 5000.0
dampers = [1, 2, 3, 4]     # the legs recorded in this file
"""


def qs_text(rows=40, rate=30.0, extra_cols=()):
    header = ["time_s", "stroke_m", "force_N", *extra_cols]
    lines = [",".join(header)]
    for i in range(rows):
        cells = [repr(i / rate), repr(2e-4 * i / rate), repr(-50.0 * i)] + ["1.5"] * len(extra_cols)
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def drop_text(rows=40, rate=5000.0, dampers=(1, 2, 3, 4), skip=(), extra_cols=()):
    cols = ["time_s"]
    for k in dampers:
        cols += [f"stroke_m_{k}", f"main_force_N_{k}", f"aux_force_N_{k}"]
    cols.append("accel_m_s2")
    cols = [c for c in cols if c not in skip] + list(extra_cols)
    lines = [",".join(cols)]
    for i in range(rows):
        vals = {"time_s": i / rate, "accel_m_s2": -9.81}
        for k in dampers:
            vals[f"stroke_m_{k}"] = 1e-4 * i * k
            vals[f"main_force_N_{k}"] = -10.0 * i * k
            vals[f"aux_force_N_{k}"] = 3.0 * k
        lines.append(",".join(repr(vals.get(c, 0.25)) for c in cols))
    return "\n".join(lines) + "\n"


def make(folder: Path, manifest=SPEC_MANIFEST, **files: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "manifest.toml").write_text(manifest)
    defaults = {"qs_d1.csv": qs_text(), "drop_c1.csv": drop_text()}
    defaults.update({k.replace("__", "."): v for k, v in files.items()})
    for name, text in defaults.items():
        (folder / name).write_text(text) if isinstance(text, str) else (folder / name).write_bytes(text)
    return folder


# ------------------------------------------------------------------ reading


def test_spec_example_reads(tmp_path):
    ds = load_dataset(make(tmp_path / "my-campaign"))
    assert isinstance(ds, Dataset)
    assert (ds.name, ds.description, ds.format, ds.synthetic) == ("my-campaign", "free text", "lsd-recordings/1", False)
    assert ds.path == tmp_path / "my-campaign"
    qs, drop = ds.tests
    assert isinstance(qs, QuasiStaticTest) and isinstance(drop, DropTest)
    assert (qs.id, qs.kind, qs.damper, qs.file, qs.speed_m_s, qs.sample_rate_hz) == (
        "qs-d1", "quasi_static", 1, "qs_d1.csv", 2.0e-4, 30.0)
    assert type(qs.damper) is int and type(qs.speed_m_s) is float
    assert (drop.id, drop.kind, drop.condition, drop.drop_height_m, drop.sample_rate_hz, drop.dampers) == (
        "drop-c1", "drop", 1, 0.04, 5000.0, (1, 2, 3, 4))
    assert qs.n_samples == 40 and drop.n_samples == 40
    assert qs.time_s[1] == 1 / 30.0
    assert qs.force_N[3] == -150.0
    assert list(drop.stroke_m) == [1, 2, 3, 4]
    assert drop.stroke_m[3][2] == 1e-4 * 2 * 3
    assert drop.accel_m_s2 is not None and np.all(drop.accel_m_s2 == -9.81)
    assert drop.missing_channels() == ()
    assert qs.missing_channels() == ()
    assert qs.duration_s == pytest.approx(39 / 30.0)


def test_arrays_are_float64_readonly_contiguous(tmp_path):
    ds = load_dataset(make(tmp_path / "ds"))
    qs, drop = ds.tests
    arrays = [qs.time_s, qs.stroke_m, qs.force_N, drop.time_s, drop.accel_m_s2,
              *drop.stroke_m.values(), *drop.main_force_N.values(), *drop.aux_force_N.values()]
    for a in arrays:
        assert a.dtype == np.float64 and a.ndim == 1
        assert not a.flags.writeable
        assert a.flags.c_contiguous
        with pytest.raises(ValueError):
            a[0] = 1.0


def test_records_are_immutable(tmp_path):
    ds = load_dataset(make(tmp_path / "ds"))
    qs, drop = ds.tests
    with pytest.raises(dataclasses.FrozenInstanceError):
        qs.damper = 2  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        ds.name = "x"  # type: ignore[misc]
    with pytest.raises(TypeError):
        drop.stroke_m[1] = np.zeros(3)  # type: ignore[index]
    with pytest.raises(TypeError):
        qs.extra["x"] = 1  # type: ignore[index]
    with pytest.raises(TypeError):
        hash(qs)


def test_unknown_keys_and_optional_keys_are_kept(tmp_path):
    manifest = SPEC_MANIFEST.replace(
        'description = "free text"',
        'description = "free text"\noperator = "J. Doe"\n[rig]\nname = "A"\ncal = [1.0, 2.0]\n',
    ).replace(
        "sample_rate_hz = 30.0",
        'sample_rate_hz = 30.0\ntemperature_K = 293.15\nnotes = "second run"\nrepeat = 2\nlab = "B12"\n'
        "gains = [1, 2]\n",
    )
    ds = load_dataset(make(tmp_path / "ds", manifest))
    assert ds.extra["operator"] == "J. Doe"
    assert ds.extra["rig"]["cal"] == (1.0, 2.0)
    qs = ds.get("qs-d1")
    assert (qs.temperature_K, qs.notes, qs.repeat) == (293.15, "second run", 2)
    assert dict(qs.extra) == {"lab": "B12", "gains": (1, 2)}
    drop = ds.get("drop-c1")
    assert (drop.temperature_K, drop.notes, drop.repeat) == (None, None, None)
    assert dict(drop.extra) == {}


def test_extra_columns_are_kept(tmp_path):
    folder = make(
        tmp_path / "ds",
        qs_d1__csv=qs_text(extra_cols=("oil_temp_C", "stroke_m_1")),
        drop_c1__csv=drop_text(extra_cols=("pressure_Pa_1", "stroke_m", "load cell 2")),
    )
    ds = load_dataset(folder)
    qs, drop = ds.tests
    assert list(qs.extra_columns) == ["oil_temp_C", "stroke_m_1"]
    assert np.all(qs.extra_columns["oil_temp_C"] == 1.5)
    assert list(drop.extra_columns) == ["pressure_Pa_1", "stroke_m", "load cell 2"]
    assert drop.missing_channels() == ()


def test_missing_channels_are_reported(tmp_path):
    folder = make(tmp_path / "ds", drop_c1__csv=drop_text(skip=("aux_force_N_3", "accel_m_s2", "stroke_m_4")))
    drop = load_dataset(folder).get("drop-c1")
    assert drop.missing_channels() == ("aux_force_N_3", "stroke_m_4", "accel_m_s2")
    assert list(drop.aux_force_N) == [1, 2, 4]
    assert list(drop.stroke_m) == [1, 2, 3]
    assert list(drop.main_force_N) == [1, 2, 3, 4]
    assert drop.accel_m_s2 is None


def test_minimal_drop_file(tmp_path):
    manifest = SPEC_MANIFEST.replace("dampers = [1, 2, 3, 4]", "dampers = [2]")
    text = "time_s,stroke_m_2\n" + "".join(f"{i / 5000.0!r},{1e-3 * i!r}\n" for i in range(10))
    drop = load_dataset(make(tmp_path / "ds", manifest, drop_c1__csv=text)).get("drop-c1")
    assert drop.dampers == (2,)
    assert drop.missing_channels() == ("main_force_N_2", "aux_force_N_2", "accel_m_s2")


def test_dataset_helpers(tmp_path):
    manifest = SPEC_MANIFEST + """
[[tests]]
id = "qs-d3"
kind = "quasi_static"
damper = 3
file = "qs_d3.csv"
speed_m_s = 2.0e-4
sample_rate_hz = 30.0

[[tests]]
id = "drop-c2"
kind = "drop"
condition = 2
drop_height_m = 0.10
file = "drop_c2.csv"
sample_rate_hz = 5000.0
dampers = [5, 6]
"""
    ds = load_dataset(make(tmp_path / "ds", manifest, qs_d3__csv=qs_text(),
                           drop_c2__csv=drop_text(dampers=(5, 6))))
    assert [t.id for t in ds] == ["qs-d1", "drop-c1", "qs-d3", "drop-c2"]
    assert len(ds) == 4
    assert [t.id for t in ds.quasi_static()] == ["qs-d1", "qs-d3"]
    assert [t.id for t in ds.quasi_static(damper=3)] == ["qs-d3"]
    assert ds.quasi_static(damper=2) == ()
    assert [t.id for t in ds.drops()] == ["drop-c1", "drop-c2"]
    assert [t.id for t in ds.drops(condition=2)] == ["drop-c2"]
    assert ds.dampers() == (1, 2, 3, 4, 5, 6)
    assert ds.get("drop-c2").drop_height_m == 0.10
    with pytest.raises(KeyError, match="no test with id 'nope'"):
        ds.get("nope")


def test_name_and_description_default(tmp_path):
    manifest = SPEC_MANIFEST.replace('name = "my-campaign"\n', "").replace('description = "free text"\n', "")
    ds = load_dataset(make(tmp_path / "folder-name", manifest))
    assert (ds.name, ds.description) == ("folder-name", "")


def test_synthetic_flag(tmp_path):
    ds = load_dataset(make(tmp_path / "a", SPEC_MANIFEST.replace('name = "my-campaign"', 'name = "x"\nsynthetic = true')))
    assert ds.synthetic is True
    ds = load_dataset(make(tmp_path / "b", SPEC_MANIFEST.replace('name = "my-campaign"', 'name = "x"\nsynthetic = false')))
    assert ds.synthetic is False


@pytest.mark.parametrize(
    "transform",
    [
        pytest.param(lambda s: s.replace("\n", "\r\n"), id="crlf"),
        pytest.param(lambda s: s.replace("\n", "\r"), id="cr"),
        pytest.param(lambda s: "\ufeff" + s, id="utf8-bom"),
        pytest.param(lambda s: s.replace(",", " , "), id="spaces-around-cells"),
        pytest.param(lambda s: s.replace(",", ",\t"), id="tabs-after-commas"),
        pytest.param(lambda s: s + "\n\n  \n", id="trailing-blank-lines"),
        pytest.param(lambda s: s.rstrip("\n"), id="no-final-newline"),
        pytest.param(lambda s: s.replace("time_s", '"time_s"', 1), id="quoted-header-name"),
        pytest.param(lambda s: s.replace("-50.0,", "-50,").replace("-100.0", "-1.0e2"), id="number-spellings"),
    ],
)
def test_harmless_spellings_read_the_same(tmp_path, transform):
    base = load_dataset(make(tmp_path / "base"))
    folder = make(tmp_path / "var", qs_d1__csv=transform(qs_text()), drop_c1__csv=transform(drop_text()))
    assert load_dataset(folder) == base


def test_quoted_number_cells_are_read(tmp_path):
    text = qs_text().replace("\n0.0,", '\n"0.0",', 1)
    assert load_dataset(make(tmp_path / "ds", qs_d1__csv=text)) == load_dataset(make(tmp_path / "b"))


def test_limits_are_inclusive_and_tolerances_honoured(tmp_path):
    # QS mean rate 0.66 % off, drop step jitter 0.5 %, stroke -0.9 mm, |force| = 1 MN: all valid.
    manifest = SPEC_MANIFEST.replace("sample_rate_hz = 30.0", "sample_rate_hz = 30.2")
    lines = drop_text().split("\n")
    cells = lines[10].split(",")
    cells[0] = repr(9.005 / 5000.0)
    lines[10] = ",".join(cells)
    qs = qs_text().replace("\n0.0,0.0,", "\n0.0,-0.0009,").replace("-150.0", "-1000000.0")
    ds = load_dataset(make(tmp_path / "ds", manifest, qs_d1__csv=qs, drop_c1__csv="\n".join(lines)))
    assert ds.get("qs-d1").stroke_m[0] == -0.0009
    assert ds.get("qs-d1").force_N[3] == -1e6


def test_equality_ignores_path(tmp_path):
    a = load_dataset(make(tmp_path / "a"))
    b = load_dataset(make(tmp_path / "b"))
    assert a == b and a.path != b.path
    c = load_dataset(make(tmp_path / "c", qs_d1__csv=qs_text().replace("-150.0", "-151.0")))
    assert a != c
    assert a.tests[1] == b.tests[1]


# ------------------------------------------------------------------ truth


def test_truth_is_separate(tmp_path):
    folder = make(tmp_path / "ds")
    assert load_truth(folder) is None
    (folder / "truth.toml").write_text("[mean]\nair_content = 1e-3\n")
    assert load_truth(folder) == {"mean": {"air_content": 1e-3}}
    (folder / "truth.toml").write_bytes(b"\xff\xfe broken = ")
    load_dataset(folder)  # load_dataset never reads truth.toml
    with pytest.raises(RecordingError) as info:
        load_truth(folder)
    assert info.value.file == "truth.toml"


# ------------------------------------------------------------------ records


def test_record_construction_from_arrays():
    t = np.arange(5) / 30.0
    qs = QuasiStaticTest.new("my test/1", 2, t, np.zeros(5), np.ones(5), speed_m_s=1e-3, sample_rate_hz=30.0)
    assert qs.file == "my_test_1.csv"
    assert qs.dampers == (2,)
    src = np.zeros(5)
    drop = DropTest.new("d", 1, 0.04, np.arange(5) / 5e3, {3: src, 1: src}, sample_rate_hz=5e3,
                        aux_force_N={2: src})
    assert drop.dampers == (1, 2, 3)
    assert list(drop.stroke_m) == [1, 3]
    assert drop.missing_channels() == (
        "main_force_N_1", "aux_force_N_1",
        "stroke_m_2", "main_force_N_2",
        "main_force_N_3", "aux_force_N_3",
        "accel_m_s2",
    )
    src[0] = 7.0  # records hold private copies
    assert drop.stroke_m[1][0] == 0.0
    assert list(drop.columns()) == ["time_s", "stroke_m_1", "aux_force_N_2", "stroke_m_3"]


def test_record_structure_is_checked():
    t = np.arange(5.0)
    with pytest.raises(ValueError, match="as many samples"):
        QuasiStaticTest.new("a", 1, t, np.zeros(4), np.zeros(5), speed_m_s=1.0, sample_rate_hz=1.0)
    with pytest.raises(ValueError, match="one-dimensional"):
        QuasiStaticTest.new("a", 1, t, np.zeros((5, 1)), np.zeros(5), speed_m_s=1.0, sample_rate_hz=1.0)
    with pytest.raises(TypeError, match="integer"):
        QuasiStaticTest.new("a", True, t, t, t, speed_m_s=1.0, sample_rate_hz=1.0)
    with pytest.raises(ValueError, match="name of a channel"):
        QuasiStaticTest.new("a", 1, t, t, t, speed_m_s=1.0, sample_rate_hz=1.0, extra_columns={"time_s": t})
    with pytest.raises(ValueError, match="name of a channel"):
        DropTest.new("d", 1, 0.1, t, {1: t}, sample_rate_hz=1.0, extra_columns={"main_force_N_1": t})


# ------------------------------------------------------------------ the error type


def test_recording_error_shape():
    err = RecordingError("qs_d1.csv", "line 17, column 'force_N'", "empty cell")
    assert str(err) == "qs_d1.csv, line 17, column 'force_N': empty cell"
    assert (err.file, err.where, err.what) == ("qs_d1.csv", "line 17, column 'force_N'", "empty cell")
    assert str(RecordingError("manifest.toml", "", "x\ny")) == "manifest.toml: x y"
    again = pickle.loads(pickle.dumps(err))
    assert (again.file, again.where, again.what) == (err.file, err.where, err.what)
    assert issubclass(RecordingError, Exception) and not issubclass(RecordingError, ValueError)


# ------------------------------------------------------------------ isolation


def test_data_package_imports_nothing_of_jax_or_the_rest_of_lsdjax():
    """Static check of every module of lsdjax.data: no JAX, and of the rest of lsdjax only the error
    hierarchy (``lsdjax.errors``, plain Python: RecordingError is an LsdjaxError)."""
    for path in SRC.glob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:  # relative: inside lsdjax.data, or the error hierarchy one level up
                    assert node.level == 1 or (node.level == 2 and node.module == "errors"), \
                        f"{path.name}: relative import leaves lsdjax.data"
                    continue
                names = [node.module or ""]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                assert top not in {"jax", "jaxlib", "equinox", "diffrax", "optax", "optimistix"}, (path.name, name)
                assert top != "lsdjax" or name.startswith("lsdjax.data"), (path.name, name)


def test_data_package_runs_without_jax():
    """Import lsdjax.data with the parent package stubbed out: jax never loads, nor any of lsdjax but
    lsdjax.data and lsdjax.errors."""
    code = (
        "import sys, types\n"
        "m = types.ModuleType('lsdjax'); m.__path__ = [sys.argv[1]]; sys.modules['lsdjax'] = m\n"
        "import lsdjax.data, lsdjax.data.__main__\n"
        "bad = sorted(k for k in sys.modules if k.split('.')[0] in ('jax', 'jaxlib') "
        "or (k.startswith('lsdjax.') and not k.startswith('lsdjax.data') and k != 'lsdjax.errors'))\n"
        "print(bad); sys.exit(1 if bad else 0)\n"
    )
    res = subprocess.run([sys.executable, "-c", code, str(SRC.parent)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


def test_public_api():
    for name in data.__all__:
        assert hasattr(data, name), name
    assert data.FORMAT == "lsd-recordings/1"
