"""Property: whatever is done to a valid dataset, load_dataset either returns a
complete, valid Dataset or raises RecordingError -- nothing else escapes, and
nothing partial comes back.

A valid dataset is drawn (sizes, dampers, channels) and written with
``write_dataset``; then one random mutation is applied to its bytes: a cell,
a header name, a manifest key (removed, retyped, added), a truncation, byte
corruption (flip, insert, delete), a re-encoding (latin-1, cp1252, UTF-8 with
BOM, UTF-16, UTF-32), a swap of two lines, a deleted file.

Outcomes, by what the mutation is known to do:

* ``harmless`` (re-encodings that leave the bytes of ASCII text unchanged,
  a UTF-8 BOM, CRLF line ends): the Dataset equals the original.
* ``harmful`` (a deleted data file, UTF-16/32, an emptied file): RecordingError.
* ``maybe`` (everything else): RecordingError, or a Dataset that is complete
  -- one record per ``[[tests]]`` table of the mutated manifest, records of
  untouched files equal to the originals, and every record passes the
  writer's checks (it is rewritten with ``write_dataset`` and read back equal).
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from functools import lru_cache
from pathlib import Path

import numpy as np
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from lsdjax.data import Dataset, RecordingError, load_dataset, write_dataset
from lsdjax.data._example import example_drop, example_quasi_static

Files = dict[str, bytes]


@lru_cache(maxsize=None)
def base(qs_rows: int, drop_rows: int, n_dampers: int, aux: bool, accel: bool) -> tuple[Files, Dataset]:
    """A valid dataset's files (bytes) and the Dataset they hold."""
    dampers = tuple(range(1, n_dampers + 1))
    tests = [example_quasi_static(k, rows=qs_rows) for k in dampers[:2]]
    tests.append(example_drop(1, rows=drop_rows, dampers=dampers, aux=aux, accel=accel))
    with tempfile.TemporaryDirectory() as tmp:
        out = write_dataset(Path(tmp) / "ds", "prop", "SYNTHETIC property base", tests, synthetic=True)
        files = {p.name: p.read_bytes() for p in sorted(out.iterdir())}
        ds = load_dataset(out)
    return files, ds


BAD_CELLS = ["", " ", "abc", "nan", "NaN", "inf", "-inf", "1e999", "0x10", "1.0.0", "--1", "1,2", '"', '"1.0"',
             "1_0", "\u0661", "\x00", "-0", "+.5", "5.", "1e-400", "-1e6", "2e6", "-0.002"]
ODD_NAMES = ["", " ", "x", "time_s", "stroke_m", "force_N", "stroke_m_1", "stroke_m_9", "stroke_m_01", "Force_N",
             "main_force_N_2", "aux_force_N_1", "accel_m_s2", "a,b", '"q"']
TOML_VALUES = st.one_of(
    st.integers(-3, 3),
    st.sampled_from([0.0, -0.0, -1.0, 1e-9, 30.0, 5000.0, 1e300, float("nan"), float("inf"), float("-inf")]),
    st.text(max_size=6),
    st.booleans(),
    st.lists(st.integers(-1, 5), max_size=4),
    st.just([1.5]),
)


def csv_names(files: Files) -> list[str]:
    return [n for n in files if n.endswith(".csv")]


@st.composite
def mutations(draw, files: Files):
    """(mutated files, names of the files touched, class)."""
    files = dict(files)
    kind = draw(st.sampled_from(
        ["cell", "header", "manifest-key", "truncate", "flip", "insert", "delete-bytes", "encode", "swap-lines",
         "delete-file", "crlf", "empty-file"]))
    name = draw(st.sampled_from(sorted(files)))
    data = files[name]
    cls = "maybe"
    if kind == "cell":
        name = draw(st.sampled_from(csv_names(files)))
        lines = files[name].decode().split("\n")
        i = draw(st.integers(1, len(lines) - 2))
        cells = lines[i].split(",")
        j = draw(st.integers(0, len(cells) - 1))
        cells[j] = draw(st.one_of(st.sampled_from(BAD_CELLS), st.floats().map(repr), st.text(max_size=4)))
        lines[i] = ",".join(cells)
        files[name] = "\n".join(lines).encode("utf-8", "surrogatepass")
    elif kind == "header":
        name = draw(st.sampled_from(csv_names(files)))
        lines = files[name].decode().split("\n")
        cells = lines[0].split(",")
        j = draw(st.integers(0, len(cells) - 1))
        cells[j] = draw(st.one_of(st.sampled_from(ODD_NAMES + cells), st.text(max_size=5)))
        lines[0] = ",".join(cells)
        files[name] = "\n".join(lines).encode("utf-8", "surrogatepass")
    elif kind == "manifest-key":
        name = "manifest.toml"
        doc = tomllib.loads(files[name].decode())
        tables = [doc, *doc["tests"]]
        t = draw(st.sampled_from(tables))
        op = draw(st.sampled_from(["delete", "set", "add", "drop-test", "dup-test"]))
        if op == "delete":
            del t[draw(st.sampled_from(sorted(t)))]
        elif op == "set":
            t[draw(st.sampled_from(sorted(t)))] = draw(TOML_VALUES)
        elif op == "add":
            t[draw(st.sampled_from(["rig", "operator", "note2", "k"]))] = draw(
                st.one_of(st.integers(), st.text(max_size=5), st.lists(st.booleans(), max_size=2)))
        elif op == "drop-test":
            doc["tests"].pop(draw(st.integers(0, len(doc["tests"]) - 1)))
        else:
            doc["tests"].append(dict(draw(st.sampled_from(doc["tests"]))))
        files[name] = tomli_w.dumps(doc).encode()
    elif kind == "truncate":
        n = len(data)
        files[name] = data[: draw(st.one_of(st.integers(0, n - 1), st.integers(max(0, n - 60), n - 1)))]
        if len(files[name].strip()) == 0:
            cls = "harmful"
    elif kind == "flip":
        i = draw(st.integers(0, len(data) - 1))
        files[name] = data[:i] + bytes([data[i] ^ draw(st.integers(1, 255))]) + data[i + 1:]
    elif kind == "insert":
        i = draw(st.integers(0, len(data)))
        files[name] = data[:i] + draw(st.binary(min_size=1, max_size=4)) + data[i:]
    elif kind == "delete-bytes":
        i = draw(st.integers(0, len(data) - 1))
        files[name] = data[:i] + data[i + draw(st.integers(1, 8)):]
    elif kind == "encode":
        enc = draw(st.sampled_from(["latin-1", "cp1252", "utf-8-sig", "utf-16", "utf-32"]))
        files[name] = data.decode().encode(enc)
        cls = "harmful" if enc.startswith(("utf-16", "utf-32")) else "harmless"
    elif kind == "swap-lines":
        lines = data.split(b"\n")
        i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
        lines[i], lines[j] = lines[j], lines[i]
        files[name] = b"\n".join(lines)
    elif kind == "delete-file":
        name = draw(st.sampled_from(csv_names(files) + ["manifest.toml"]))
        del files[name]
        cls = "harmful"
    elif kind == "crlf":
        files[name] = data.replace(b"\n", b"\r\n")
        cls = "harmless"
    elif kind == "empty-file":
        files[name] = b""
        cls = "harmful"
    return files, name, cls, kind


def manifest_test_count(files: Files) -> int | None:
    try:
        return len(tomllib.loads(files["manifest.toml"].decode("utf-8-sig"))["tests"])
    except Exception:  # noqa: BLE001 - the mutated manifest may be anything
        return None


def check_complete(ds: Dataset, files: Files, touched: str, original: Dataset) -> None:
    n = manifest_test_count(files)
    assert n is not None, "a dataset came back from a manifest that is not even TOML"
    assert len(ds.tests) == n
    by_id = {t.id: t for t in original.tests}
    for t in ds.tests:
        assert t.n_samples >= 2
        for a in t.columns().values():
            assert a.shape == (t.n_samples,) and a.dtype == np.float64 and np.isfinite(a).all()
        if t.file != touched and touched != "manifest.toml" and t.id in by_id:
            assert t == by_id[t.id], f"{t.id} changed though its file was not touched"
    # Every record passes the writer's checks, and the whole dataset survives a round trip.
    syn = ds.synthetic and ds.description.startswith("SYNTHETIC")
    with tempfile.TemporaryDirectory() as tmp:
        out = write_dataset(Path(tmp) / "again", ds.name or "x", ds.description, ds.tests, synthetic=syn,
                            extra_manifest=ds.extra)
        again = load_dataset(out)
    assert again.tests == ds.tests and again.name == (ds.name or "x") and again.extra == ds.extra


# LSD_PROPERTY_EXAMPLES=5000 for a deeper run.
EXAMPLES = int(os.environ.get("LSD_PROPERTY_EXAMPLES", "600"))


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    sizes=st.tuples(st.integers(2, 12), st.integers(2, 12), st.integers(1, 4), st.booleans(), st.booleans()),
    data=st.data(),
)
def test_mutated_dataset_is_whole_or_refused(sizes, data):
    files, original = base(*sizes)
    mutated, touched, cls, kind = data.draw(mutations(files), label="mutation")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "ds"
        folder.mkdir()
        for name, content in mutated.items():
            (folder / name).write_bytes(content)
        try:
            ds = load_dataset(folder)
        except RecordingError as err:
            event(f"{kind}: refused")
            assert cls != "harmless", f"{kind}: a harmless mutation was refused: {err}"
            msg = str(err)
            assert "\n" not in msg and err.file and err.what
            assert msg.startswith(err.file)
            return
    event(f"{kind}: accepted")
    assert cls != "harmful", f"{kind} of {touched} was accepted"
    if cls == "harmless":
        assert ds == original
    else:
        check_complete(ds, mutated, touched, original)


@settings(max_examples=40, deadline=None)
@given(junk=st.binary(max_size=200))
def test_arbitrary_bytes_as_manifest_or_csv(junk):
    files, _ = base(5, 5, 2, True, True)
    for target in ("manifest.toml", "qs_d1.csv", "drop_c1.csv"):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            for name, content in files.items():
                (folder / name).write_bytes(junk if name == target else content)
            try:
                load_dataset(folder)
            except RecordingError:
                pass
