"""``python -m lsdjax.data import``: rig exports -> an lsd-recordings/1 dataset (docs/data_import.md).

The worked example of the docs (data/raw-example, a SYNTHETIC rig export made from
data/synthetic-campaign) is imported, checked and compared with the campaign it was made
from; every refusal of a broken or ambiguous map is checked on a tiny raw export made here.
No JAX is needed (lsdjax.data imports none).
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from lsdjax.data import ImportMapError, RecordingError, import_raw, load_dataset, load_truth
from lsdjax.data.__main__ import main
from lsdjax.data._import import _lowpass_taps, _zero_phase  # the importer's own anti-alias filter

ROOT = Path(__file__).resolve().parents[1]
RAW_EXAMPLE = ROOT / "data" / "raw-example"
CAMPAIGN = ROOT / "data" / "synthetic-campaign"
G = 9.80665


def _maker():
    """data/raw-example/make_raw_example.py as a module (its constants say where t = 0 really is)."""
    spec = importlib.util.spec_from_file_location("make_raw_example", RAW_EXAMPLE / "make_raw_example.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """The worked example imported through the command line: (dataset folder, stdout)."""
    out = tmp_path_factory.mktemp("imp") / "raw-example-imported"
    cap = _Capture()
    with cap:
        rc = main(["import", str(RAW_EXAMPLE), "--map", str(RAW_EXAMPLE / "map.toml"), "--out", str(out)])
    assert rc == 0, cap.err
    return out, cap.out


class _Capture:
    """Capture sys.stdout/sys.stderr (a module-scoped fixture cannot use capsys)."""

    def __enter__(self):
        import io

        self._old = sys.stdout, sys.stderr
        sys.stdout, sys.stderr = self._o, self._e = io.StringIO(), io.StringIO()
        return self

    def __exit__(self, *exc):
        sys.stdout, sys.stderr = self._old
        self.out, self.err = self._o.getvalue(), self._e.getvalue()


# ----------------------------------------------------------------------------- the worked example


def test_worked_example_imports_and_passes_check(imported, capsys):
    out, stdout = imported
    assert "OK: wrote" in stdout and (out / "import_report.md").is_file()
    assert main(["check", str(out)]) == 0
    assert "is a valid lsd-recordings/1 dataset" in capsys.readouterr().out
    ds = load_dataset(out)
    assert [t.id for t in ds] == ["drop-c1", "drop-c2", "qs-d1"] and ds.synthetic
    assert ds.extra["generator"] == "lsdjax.data import"
    for t in ds.drops():
        assert t.sample_rate_hz == 5000.0 and t.time_s[0] == 0.0 and t.dampers == (1, 2, 3, 4)
    assert ds.get("qs-d1").sample_rate_hz == 30.0 and ds.get("qs-d1").n_samples == 11401


def test_missing_channels_stay_absent(imported):
    ds = load_dataset(imported[0])
    assert ds.get("drop-c1").missing_channels() == ("aux_force_N_4",)
    assert ds.get("drop-c2").missing_channels() == ()
    assert "missing channels (absent from the dataset): aux_force_N_4" in (imported[0] / "import_report.md").read_text()


def _noise_sigma(truth, test_id, name):
    """The campaign's sensor noise rms of one channel (truth.toml)."""
    n = truth["noise_rms"]
    if name.startswith("accel"):
        return n["accel_m_s2"]
    if name.startswith("stroke"):
        return n["stroke_m"]
    return n["qs_force_N"] if test_id.startswith("qs") else n["force_N"]


def test_imported_channels_equal_the_campaign_within_the_resampling_error(imported):
    """Each imported channel against the campaign record the raw example was made from.

    The raw records hold the campaign's signal band-limited to its 2.5 kHz Nyquist frequency
    (drops) and, before t = 0, a period of rest blended in over +-0.5 ms.  Importing at 5 kHz
    applies the anti-alias low-pass (pass band to 2 kHz, >= 60 dB down at 2.5 kHz), so the
    import differs from the campaign by (a) the campaign's content between 2 and 2.5 kHz --
    nearly all white sensor noise, about a quarter of its power, so about 0.3 sigma rms --
    and (b) the resampling error proper (interpolation of the jittered or 8/10 kHz time
    bases, the time-zero estimate).  (b) is measured against the campaign passed through the
    same filter: it must stay far below the noise (rms 0.1 sigma, peak 1 sigma; measured
    0.03 and 0.66 sigma at the 0.10 m impact, from cubic interpolation of the 8 kHz force
    record).  The first 5 ms of a drop are left out: they hold the blended release, spread
    by the filter's half length (3.7 ms).
    """
    camp, imp = load_dataset(CAMPAIGN), load_dataset(imported[0])
    truth = load_truth(CAMPAIGN)
    for test in imp:
        ref = camp.get(test.id)
        n = test.n_samples
        np.testing.assert_allclose(test.time_s, ref.time_s[:n], atol=1e-9)
        keep = test.time_s >= 0.005 if test.kind == "drop" else np.ones(n, bool)
        for name, y in test.columns().items():
            if name == "time_s":
                continue
            x = ref.columns()[name]
            x_filtered = _zero_phase(x[:, None], _lowpass_taps(5000.0, 2000.0, 2500.0))[:n, 0] \
                if test.kind == "drop" else x[:n]
            sigma = _noise_sigma(truth, test.id, name)
            d, d_f = (y - x[:n])[keep], (y - x_filtered)[keep]
            assert math.sqrt(np.mean(d_f**2)) < 0.1 * sigma, (test.id, name)
            assert np.abs(d_f).max() < 1.0 * sigma, (test.id, name)
            assert math.sqrt(np.mean(d**2)) < 0.75 * sigma, (test.id, name)


def test_time_zero_is_where_the_raw_example_put_it(imported):
    """The trigger edge is a linear 0.2 ms ramp (found to float precision); the release
    detection's noise-induced uncertainty (2 ms mean of 0.5 m/s2 noise, slope g per 2 ms) is
    some 20 us, so 50 us is allowed; the quasi-static offset is given."""
    m = _maker()
    ds = load_dataset(imported[0])
    assert abs(ds.get("drop-c1").extra["time_zero_raw_s"] - m.C1_T0_S) < 1e-6
    assert abs(ds.get("drop-c2").extra["time_zero_raw_s"] - m.C2_T0_S) < 50e-6
    assert ds.get("qs-d1").extra["time_zero_raw_s"] == m.QS_T0_S
    # Zero-phase filtering keeps the release where it is: the band-limited fall from 0 to -g
    # is half-way at t = 0.
    for t in ds.drops():
        assert -0.75 * G < t.accel_m_s2[0] < -0.25 * G, t.id


def test_report_says_what_was_mapped_scaled_shifted_resampled(imported):
    text = (imported[0] / "import_report.md").read_text()
    for phrase in ("trigger column 'TRIG [V]'", "release detected", "offset_s = 12.5", "non-uniform",
                   "Kaiser-window FIR", "one sample in 4 kept", "dropped: 40.01 ms before t = 0",
                   "not mapped (ignored): `Temp [degC]`", "−2500 N/V × raw", "9.80665 m/s2/g × (raw − 1)",
                   "−0.001 m/mm × (raw − 60.12)", "SYNTHETIC"):
        assert phrase in text, phrase
    assert text == imported[1].split("\nOK: wrote")[0].rstrip("\n") + "\n"  # printed as written


def test_raw_example_is_small_synthetic_and_regenerates_byte_for_byte(tmp_path):
    files = sorted(p for p in RAW_EXAMPLE.iterdir() if p.is_file())
    assert sum(p.stat().st_size for p in files) < 2_000_000
    assert "SYNTHETIC" in (RAW_EXAMPLE / "README.md").read_text()
    written = _maker().make(tmp_path)
    assert {p.name for p in written} == {p.name for p in files if p.suffix == ".csv"}
    for p in written:
        assert p.read_bytes() == (RAW_EXAMPLE / p.name).read_bytes(), p.name


# ----------------------------------------------------------------------------- a tiny rig export

RELEASE_S = 0.005  # raw clock time of the tiny export's release


def _write_small_raw(raw: Path, accel_sign: float = 1.0) -> None:
    """A 30 ms drop export at 20 kHz (trigger, one leg, accelerometer in g reading +1 at rest)
    and a 4.8 s quasi-static machine log at 25 Hz (on the output grid once shifted by 3 s)."""
    raw.mkdir(parents=True, exist_ok=True)
    t = np.arange(600) / 20000.0
    rel = t - RELEASE_S
    w = np.clip(rel / 1e-3 + 0.5, 0.0, 1.0)
    stroke_mm = 1e3 * 20.0 * np.clip(rel, 0.0, None) ** 2
    lines = ["Time [ms],TRIG,LVDT1,LC1,ACC,Spare"]
    for i in range(t.shape[0]):
        lines.append(f"{1e3 * t[i]:.4f},{5.0 * (rel[i] >= 0):.3f},{50.0 - stroke_mm[i]:.5f},{0.5 * w[i]:.5f},"
                     f"{accel_sign * (1.0 - w[i]):.5f},0")
    (raw / "drop.csv").write_text("\n".join(lines) + "\n")
    tq = 3.0 + np.arange(120) / 25.0
    rows = [f"{x:.2f},{10.0 + 0.2 * (x - 3.0):.6f},{0.1 + 0.01 * (x - 3.0):.6f}" for x in tq]
    (raw / "qs.csv").write_text("t,Pos,Load\n" + "\n".join(rows) + "\n")


def _base_map() -> dict:
    """A valid map of the tiny export (two tests: a drop and a quasi-static run)."""
    return {
        "format": "lsd-import-map/1",
        "name": "tiny",
        "description": "tiny test export",
        "tests": [
            {"id": "drop-a", "kind": "drop", "condition": 1, "drop_height_m": 0.04, "file": "drop.csv",
             "rate_hz": 5000.0, "time": {"column": "Time [ms]", "unit": "ms"},
             "zero": {"trigger": "TRIG", "threshold": 2.5},
             "channels": [
                 {"quantity": "stroke", "leg": 1, "column": "LVDT1", "unit": "mm", "offset": 50.0, "sign": -1},
                 {"quantity": "main_force", "leg": 1, "column": "LC1", "unit": "kN", "sign": -1},
                 {"quantity": "accel", "column": "ACC", "unit": "g", "offset": 1.0},
             ]},
            {"id": "qs-a", "kind": "quasi_static", "damper": 1, "speed_m_s": 2e-4, "file": "qs.csv",
             "rate_hz": 25.0, "time": {"column": "t", "unit": "s"}, "zero": {"offset_s": 3.0},
             "channels": [
                 {"quantity": "stroke", "column": "Pos", "unit": "mm", "offset": 10.0},
                 {"quantity": "force", "column": "Load", "unit": "kN", "sign": -1},
             ]},
        ],
    }


def _run(tmp_path: Path, mutate=None, accel_sign: float = 1.0, **kw):
    """Import the tiny export with the map ``mutate(map)`` makes; return (result, out folder)."""
    raw = tmp_path / "raw"
    _write_small_raw(raw, accel_sign)
    doc = _base_map()
    if mutate is not None:
        mutate(doc)
    (raw / "map.toml").write_text(tomli_w.dumps(doc))
    out = tmp_path / "out"
    return import_raw(raw, out, raw / "map.toml", **kw), out


def test_tiny_export_imports(tmp_path):
    res, out = _run(tmp_path)
    ds = load_dataset(out)
    drop, qs = ds.get("drop-a"), ds.get("qs-a")
    assert drop.dampers == (1,) and drop.missing_channels() == ("aux_force_N_1",)
    assert abs(drop.extra["time_zero_raw_s"] - RELEASE_S) < 26e-6  # the 0/5 V step: half a raw sample
    t = drop.time_s
    late = t > 0.004  # past the release and the filter's half length
    np.testing.assert_allclose(drop.stroke_m[1][late], 20.0 * (t[late] - 25e-6) ** 2, atol=2e-6)  # t0 found half a sample early
    np.testing.assert_allclose(drop.accel_m_s2[late], -G, atol=1e-3)
    np.testing.assert_allclose(drop.main_force_N[1][late], -500.0, atol=0.5)
    np.testing.assert_allclose(qs.stroke_m, 2e-4 * qs.time_s, atol=1e-9)  # on the grid: copied
    np.testing.assert_allclose(qs.force_N, -100.0 - 10.0 * qs.time_s, atol=1e-6)
    assert "its samples lie on the output grid: copied" in res.report


def test_release_detection_and_linear_interpolation(tmp_path):
    def detect(doc):
        doc["tests"][0]["zero"] = {"detect": "release"}
        doc["tests"][0]["interpolation"] = "linear"

    res, out = _run(tmp_path, detect)
    t0 = load_dataset(out).get("drop-a").extra["time_zero_raw_s"]
    assert abs(t0 - RELEASE_S) < 30e-6 and "release detected" in res.report


def test_a_layout_is_shared_and_its_channels_extended(tmp_path):
    def layout(doc):
        d = doc["tests"][0]
        doc["layouts"] = {"rig": {"time": d.pop("time"), "rate_hz": d.pop("rate_hz"),
                                  "channels": d.pop("channels")[:2]}}
        d["layout"] = "rig"
        d["channels"] = [{"quantity": "accel", "column": "ACC", "unit": "g", "offset": 1.0}]

    _, out = _run(tmp_path, layout)
    assert load_dataset(out).get("drop-a").missing_channels() == ("aux_force_N_1",)


def test_falling_trigger_edge(tmp_path):
    """The accelerometer column (1 g at rest, 0 in free fall, raised-cosine blend centred on the
    release) used as a falling trigger through 0.5: found at the release itself."""
    _, out = _run(tmp_path, _set(["tests", 0, "zero"], {"trigger": "ACC", "threshold": 0.5, "edge": "falling"}))
    assert abs(load_dataset(out).get("drop-a").extra["time_zero_raw_s"] - RELEASE_S) < 1e-7


def test_several_files_must_say_which_column_is_which(tmp_path):
    raw = tmp_path / "raw"
    _write_small_raw(raw)
    (raw / "drop2.csv").write_bytes((raw / "drop.csv").read_bytes())
    doc = _base_map()
    test = doc["tests"][0]
    test.pop("file")
    test["files"] = ["drop.csv", "drop2.csv"]
    (raw / "map.toml").write_text(tomli_w.dumps(doc))
    with pytest.raises(ImportMapError, match="column 'LVDT1' is in several files .*say which with file"):
        import_raw(raw, tmp_path / "out", raw / "map.toml")
    for ch in test["channels"]:
        ch["file"] = "drop.csv"
    test["zero"]["file"] = "drop.csv"
    (raw / "map.toml").write_text(tomli_w.dumps(doc))
    with pytest.raises(ImportMapError, match="'drop2.csv' is listed, but no channel and no trigger uses it"):
        import_raw(raw, tmp_path / "out", raw / "map.toml")
    test["channels"][2]["file"] = "drop2.csv"  # the acceleration from the second file: both are used
    (raw / "map.toml").write_text(tomli_w.dumps(doc))
    import_raw(raw, tmp_path / "out", raw / "map.toml")
    assert load_dataset(tmp_path / "out").get("drop-a").extra["imported_from"] == ("drop.csv", "drop2.csv")


def test_unit_and_scale_may_agree(tmp_path):
    def both(doc):
        doc["tests"][0]["channels"][0]["scale"] = 0.001

    _run(tmp_path, both)


# ----------------------------------------------------------------------------- refusals of the map


def _set(path, value):
    """A mutation that sets ``doc[path...] = value`` (ints index arrays)."""
    def mutate(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return mutate


def _drop(path):
    """A mutation that deletes ``doc[path...]``."""
    def mutate(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]
    return mutate


def _append_channel(test, channel):
    def mutate(doc):
        doc["tests"][test]["channels"].append(channel)
    return mutate


STROKE = {"quantity": "stroke", "leg": 1, "column": "LVDT1", "unit": "mm", "offset": 50.0, "sign": -1}
T0 = "[[tests]] #1 (id 'drop-a')"
T1 = "[[tests]] #2 (id 'qs-a')"

MAP_REFUSALS = {
    # name: (mutation, where (substring), what (substring))
    "unknown top-level key": (_set(["descripton"], "x"), "key 'descripton'", "did you mean 'description'"),
    "unknown test key": (_set(["tests", 0, "rate_Hz"], 1.0), f"{T0}, key 'rate_Hz'", "did you mean 'rate_hz'"),
    "unknown zero key": (_set(["tests", 0, "zero", "treshold"], 2.5), f"{T0}, zero, key 'treshold'",
                         "did you mean 'threshold'"),
    "unknown channel key": (_set(["tests", 0, "channels", 0, "unt"], "mm"), "channels #1 (column 'LVDT1'), key 'unt'",
                            "did you mean 'unit'"),
    "key of the other kind": (_set(["tests", 0, "damper"], 1), f"{T0}, key 'damper'", "belongs to quasi_static tests"),
    "unknown kind": (_set(["tests", 0, "kind"], "drops"), f"{T0}, key 'kind'", "did you mean 'drop'"),
    "unknown quantity": (_set(["tests", 0, "channels", 1, "quantity"], "mainforce"), "channels #2",
                         "did you mean 'main_force'"),
    "column mapped twice": (_append_channel(0, {"quantity": "aux_force", "leg": 1, "column": "LC1", "unit": "kN"}),
                            "channels #4 (column 'LC1'), key 'column'", "mapped twice: to main_force_N_1"),
    "channel mapped twice": (_append_channel(0, dict(STROKE, column="Spare")), "channels #4 (column 'Spare')",
                             "channel stroke_m_1 is mapped twice"),
    "missing source column": (_set(["tests", 0, "channels", 1, "column"], "LC_1"), "channels #2 (column 'LC_1'), key 'column'",
                              "columns present: drop.csv: 'Time [ms]', 'TRIG', 'LVDT1', 'LC1', 'ACC', 'Spare'"),
    "leg 5": (_set(["tests", 0, "channels", 0, "leg"], 5), "channels #1 (column 'LVDT1'), key 'leg'", "outside 1-4"),
    "leg 0": (_set(["tests", 0, "channels", 0, "leg"], 0), "key 'leg'", "outside 1-4"),
    "no leg": (_drop(["tests", 0, "channels", 0, "leg"]), "key 'leg'", "names its leg"),
    "leg on the accelerometer": (_set(["tests", 0, "channels", 2, "leg"], 1), "key 'leg'", "belongs to no leg"),
    "leg in a quasi-static test": (_set(["tests", 1, "channels", 0, "leg"], 1), f"{T1}, channels #1", "have no leg"),
    "two time-zero rules": (_set(["tests", 0, "zero", "offset_s"], 0.0), f"{T0}, zero, key 'offset_s'",
                            "two time-zero rules at once (trigger and offset_s)"),
    "key of another zero rule": (_set(["tests", 0, "zero", "window_s"], 0.001), "zero, key 'window_s'",
                                 "belongs with 'detect', not with 'trigger'"),
    "no time-zero rule for a drop": (_drop(["tests", 0, "zero"]), f"{T0}, key 'zero'", "needs a time-zero rule"),
    "trigger without threshold": (_drop(["tests", 0, "zero", "threshold"]), "zero, key 'threshold'", "required key missing"),
    "release of a quasi-static test": (_set(["tests", 1, "zero"], {"detect": "release"}), f"{T1}, zero, key 'detect'",
                                       "finds the release of a drop"),
    "release without accelerometer": (lambda d: (d["tests"][0]["channels"].pop(2),
                                                 d["tests"][0].__setitem__("zero", {"detect": "release"})),
                                      "zero, key 'detect'", "map an accel channel"),
    "unit and scale disagree": (_set(["tests", 0, "channels", 0, "scale"], 0.01), "key 'scale'",
                                "unit 'mm' and scale = 0.01 disagree"),
    "unit of another dimension": (_set(["tests", 0, "channels", 0, "unit"], "kN"), "key 'unit'",
                                  "'kN' is a force unit, but this column needs a length unit"),
    "unknown unit": (_set(["tests", 0, "channels", 1, "unit"], "kn"), "key 'unit'", "did you mean 'kN'"),
    "signal unit without scale": (_set(["tests", 0, "channels", 1, "unit"], "V"), "key 'unit'", "give scale"),
    "neither unit nor scale": (_drop(["tests", 0, "channels", 1, "unit"]), "channels #2 (column 'LC1')",
                               "give unit"),
    "negative scale": (lambda d: d["tests"][0]["channels"][1].update(unit="V", scale=-2.0), "key 'scale'",
                       "flip the direction with sign = -1"),
    "sign 2": (_set(["tests", 0, "channels", 1, "sign"], 2), "key 'sign'", "sign must be 1 or -1"),
    "offset on time": (_set(["tests", 0, "time", "offset"], 1.0), "time, key 'offset'", "zero = { offset_s"),
    "time column missing": (_set(["tests", 0, "time", "column"], "Time"), "time, key 'column'", "columns present"),
    "unknown layout": (_set(["tests", 0, "layout"], "rgi"), "key 'layout'", "unknown layout 'rgi'"),
    "key in test and layout": (lambda d: (d.__setitem__("layouts", {"rig": {"rate_hz": 5000.0}}),
                                          d["tests"][0].__setitem__("layout", "rig")),
                               f"{T0}, key 'rate_hz'", "given both here and in layout 'rig'"),
    "file and files": (_set(["tests", 0, "files"], ["drop.csv"]), "key 'files'", "not both"),
    "raw file missing": (_set(["tests", 0, "file"], "drop_c1.csv"), f"{T0}, key 'file'",
                         "raw file 'drop_c1.csv' not found"),
    "file outside the folder": (_set(["tests", 0, "file"], "../drop.csv"), "key 'file'", "relative path inside"),
    "no stroke in a drop": (lambda d: d["tests"][0]["channels"].pop(0), "key 'channels'", "at least one stroke"),
    "no force in a quasi-static test": (lambda d: d["tests"][1]["channels"].pop(1), f"{T1}, key 'channels'",
                                        "force_N is not mapped"),
    "duplicate id": (_set(["tests", 1, "id"], "drop-a"), "[[tests]] #2 (id 'drop-a'), key 'id'", "duplicate id"),
    "wrong format": (_set(["format"], "lsd-import-map/2"), "key 'format'", "this tool reads 'lsd-import-map/1'"),
    "synthetic without SYNTHETIC": (_set(["synthetic"], True), "key 'description'", "must start with \"SYNTHETIC\""),
    "missing rate": (_drop(["tests", 0, "rate_hz"]), f"{T0}, key 'rate_hz'", "required key missing"),
    "stroke beyond full extension": (_set(["tests", 0, "channels", 0, "offset"], 45.0), "key 'offset'",
                                     "more than 1 mm beyond full extension"),
    "time zero before the record": (_set(["tests", 1, "zero", "offset_s"], 2.0), f"{T1}, zero, key 'offset_s'",
                                    "comes before the first sample of 'qs.csv'"),
}


@pytest.mark.parametrize("case", list(MAP_REFUSALS))
def test_a_broken_or_ambiguous_map_is_refused(tmp_path, case):
    mutate, where, what = MAP_REFUSALS[case]
    with pytest.raises(ImportMapError) as info:
        _run(tmp_path, mutate)
    err = info.value
    assert err.file == str(tmp_path / "raw" / "map.toml"), str(err)
    assert where in err.where, str(err)
    assert what in err.what, str(err)
    assert "\n" not in str(err)
    assert not (tmp_path / "out").exists()


def _edit_raw(tmp_path, file, edit):
    """Write the tiny export, then replace ``file`` by ``edit(its lines)``."""
    raw = tmp_path / "raw"
    _write_small_raw(raw)
    lines = (raw / file).read_text().splitlines()
    (raw / file).write_text("\n".join(edit(lines)) + "\n")


RAW_REFUSALS = {
    # name: (file, edit of its lines, where (substring), what (substring))
    "time goes back": ("drop.csv", lambda ls: ls[:100] + [ls[101], ls[100]] + ls[102:], "line 102, column 'Time [ms]'",
                       "time not strictly increasing"),
    "time repeats": ("qs.csv", lambda ls: ls[:50] + [ls[49]] + ls[51:], "line 51, column 't'", "(time repeats)"),
    "NaN time": ("drop.csv", lambda ls: ls[:7] + ["nan" + ls[7][ls[7].index(","):]] + ls[8:], "line 8, column 'Time [ms]'",
                 "NaN"),
    "empty cell of a channel": ("drop.csv", lambda ls: ls[:9] + [ls[9].replace(",0.00000,", ",,", 1)] + ls[10:],
                                "line 10, column 'LC1'", "empty cell"),
    "text in a channel": ("qs.csv", lambda ls: ls[:3] + [ls[3].rsplit(",", 1)[0] + ",n/a"] + ls[4:],
                          "line 4, column 'Load'", "NaN ('n/a')"),
    "short row": ("qs.csv", lambda ls: ls[:5] + [ls[5].rsplit(",", 1)[0]] + ls[6:], "line 6", "2 cells, but the header"),
    "trigger high from the start": ("drop.csv", lambda ls: [ls[0]] + [l.replace(",0.000,", ",5.000,", 1) for l in ls[1:]],
                                    "line 2, column 'TRIG'", "already at or above its threshold 2.5"),
}


@pytest.mark.parametrize("case", list(RAW_REFUSALS))
def test_a_broken_raw_file_is_refused_naming_file_line_and_column(tmp_path, case):
    file, edit, where, what = RAW_REFUSALS[case]
    _edit_raw(tmp_path, file, edit)
    raw = tmp_path / "raw"
    (raw / "map.toml").write_text(tomli_w.dumps(_base_map()))
    with pytest.raises(RecordingError) as info:
        import_raw(raw, tmp_path / "out", raw / "map.toml")
    err = info.value
    assert not isinstance(err, ImportMapError)
    assert err.file == str(raw / file) and where in err.where and what in err.what, str(err)
    assert not (tmp_path / "out").exists()


def test_a_record_too_short_for_its_filter_is_refused(tmp_path):
    """2 ms at 20 kHz resampled to 5 kHz: the anti-alias filter's half length (3.65 ms) leaves no output."""
    raw = tmp_path / "raw"
    raw.mkdir()
    t = np.arange(40) / 20000.0
    (raw / "x.csv").write_text("t,s\n" + "\n".join(f"{x:.6f},0.0" for x in t) + "\n")
    doc = {"format": "lsd-import-map/1", "name": "x", "tests": [
        {"id": "d", "kind": "drop", "condition": 1, "drop_height_m": 0.04, "file": "x.csv", "rate_hz": 5000.0,
         "time": {"column": "t", "unit": "s"}, "zero": {"offset_s": 0.0},
         "channels": [{"quantity": "stroke", "leg": 1, "column": "s", "unit": "m"}]}]}
    (raw / "map.toml").write_text(tomli_w.dumps(doc))
    with pytest.raises(ImportMapError, match="less than two output samples.*anti-alias filter drops the last 3.65 ms"):
        import_raw(raw, tmp_path / "out")


def test_trigger_that_never_fires_and_accelerometer_upside_down(tmp_path):
    with pytest.raises(RecordingError, match="never crosses its threshold 7"):
        _run(tmp_path / "a", _set(["tests", 0, "zero", "threshold"], 7.0))
    # An accelerometer read without its 1 g offset (+g at rest, 0 in free fall) never falls to -g/2;
    # one read with the wrong sign (-2 g at rest) starts below it: both are refused, with the convention.
    def no_offset(doc):
        doc["tests"][0]["zero"] = {"detect": "release"}
        doc["tests"][0]["channels"][2]["offset"] = 0.0

    with pytest.raises(RecordingError, match="no release found.*kinematic and upward positive"):
        _run(tmp_path / "b", no_offset)
    with pytest.raises(RecordingError, match="already at or below .* at the start.*kinematic and upward positive"):
        _run(tmp_path / "c", _set(["tests", 0, "zero"], {"detect": "release"}), accel_sign=-1.0)


# ----------------------------------------------------------------------------- the command line, no partial output


def _cli(capsys, *argv):
    rc = main(["import", *map(str, argv)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_cli_refusal_exits_2_with_one_error_line_and_writes_nothing(tmp_path, capsys):
    raw = tmp_path / "raw"
    _write_small_raw(raw)
    doc = _base_map()
    doc["tests"][0]["zero"]["treshold"] = 2.5
    (raw / "map.toml").write_text(tomli_w.dumps(doc))
    rc, out, err = _cli(capsys, raw, "--out", tmp_path / "out")  # --map defaults to RAW/map.toml
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith(f"error: {raw / 'map.toml'}, {T0}, zero, key 'treshold': unknown key")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw"]


def test_a_fault_in_a_later_test_leaves_no_partial_dataset(tmp_path, capsys):
    """The drop imports fine; the quasi-static log (the second test) is broken: nothing is written,
    not even a hidden temporary folder."""
    _edit_raw(tmp_path, "qs.csv", lambda ls: ls[:60] + [ls[59]] + ls[61:])
    raw = tmp_path / "raw"
    (raw / "map.toml").write_text(tomli_w.dumps(_base_map()))
    rc, out, err = _cli(capsys, raw, "--map", raw / "map.toml", "--out", tmp_path / "out")
    assert rc == 2 and err.count("\n") == 1 and "qs.csv, line 61, column 't'" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw"]


def test_the_output_folder_is_checked_before_the_raw_files_are_read(tmp_path, capsys):
    _edit_raw(tmp_path, "drop.csv", lambda ls: ls[:10])  # broken, but never reached
    raw = tmp_path / "raw"
    (raw / "map.toml").write_text(tomli_w.dumps(_base_map()))
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    rc, _, err = _cli(capsys, raw, "--out", out, "--overwrite")
    assert rc == 2 and "not a dataset folder" in err and (out / "notes.txt").read_text() == "mine"


def test_overwrite_replaces_an_earlier_import_only_when_asked(tmp_path, capsys):
    _, out = _run(tmp_path)
    before = (out / "manifest.toml").read_bytes()
    rc, _, err = _cli(capsys, tmp_path / "raw", "--out", out)
    assert rc == 2 and "exists" in err and "--overwrite" in err
    doc = _base_map()
    doc["description"] = "second import"
    (tmp_path / "raw" / "map.toml").write_text(tomli_w.dumps(doc))
    rc, stdout, _ = _cli(capsys, tmp_path / "raw", "--out", out, "--overwrite")
    assert rc == 0 and "OK: wrote" in stdout
    assert (out / "manifest.toml").read_bytes() != before and load_dataset(out).description == "second import"
    assert (out / "import_report.md").is_file()


def test_a_broken_toml_map_names_its_line(tmp_path, capsys):
    raw = tmp_path / "raw"
    _write_small_raw(raw)
    (raw / "map.toml").write_text('format = "lsd-import-map/1"\nname = \n')
    rc, _, err = _cli(capsys, raw, "--out", tmp_path / "out")
    assert rc == 2 and err.startswith(f"error: {raw / 'map.toml'}, line 2") and "invalid TOML" in err

