"""Synthetic campaigns' sensor errors and model-form perturbation (lsdjax.synth, issue 15 part 5).

Most tests apply :func:`lsdjax.synth.add_sensor_errors` to one noise-free simulation (the module
fixture ``clean``) instead of simulating a campaign again; the statistical tests draw long series
from the generators themselves, with tolerances from the theory of each process.
"""

import hashlib
import math
import subprocess
import sys
import tomllib
import zlib

import numpy as np
import pytest

from lsdjax import synth
from lsdjax.data import QuasiStaticTest, load_dataset, load_truth
from lsdjax.synth import Drift, Gains, Hum, LsdjaxError, ModelForm, Offsets, SensorErrors

from conftest import ROOT

NO_NOISE = {k: 0.0 for k in synth.DEFAULT_NOISE}


def _digest(folder):
    """File name -> sha256 of every file of a folder."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _columns(t):
    """Column name -> array of a record's channels that sensor errors reach."""
    if isinstance(t, QuasiStaticTest):
        return {"stroke_m": t.stroke_m, "force_N": t.force_N}
    out = {f"{ch}_{k}": v for ch in ("stroke_m", "main_force_N", "aux_force_N") for k, v in getattr(t, ch).items()}
    out["accel_m_s2"] = t.accel_m_s2
    return out


@pytest.fixture(scope="module")
def pset():
    """The bundled parameter set (configs/paper.toml)."""
    return synth.load_parameter_set(synth.default_config_path())


@pytest.fixture(scope="module")
def clean(pset):
    """Noise-free drops c1, c2 of legs 1, 2 and the quasi-static tests of dampers 1, 2."""
    tests, _ = synth.simulate_campaign(pset, [1, 2], conditions=(1, 2), quasi_static=True)
    return tests


@pytest.fixture
def canned(monkeypatch, clean):
    """make_campaign without simulating: simulate_campaign hands back the module's ``clean`` records."""
    seen = {}

    def fake(pset, legs, **kw):
        """Stands in for simulate_campaign: records its keywords, returns the clean records."""
        seen.update(kw, pset=pset)
        return list(clean), {}

    monkeypatch.setattr(synth, "simulate_campaign", fake)
    return seen


# ------------------------------------------------------------------ option strings


def test_parse_good_option_strings():
    """Every option string form parses to the documented values (aliases, defaults, legs, modes)."""
    assert synth.parse_drift("stroke_m=2e-5@0.2,force_N=5@0.1") == {
        "stroke_m": Drift(2e-5, 0.2), "main_force_N": Drift(5.0, 0.1), "aux_force_N": Drift(5.0, 0.1)}
    assert synth.parse_drift("none") == {} and synth.parse_drift("") == {}
    hum = synth.parse_hum("50:force_N=8,accel_m_s2=0.3:harmonics=0.3,0.1")
    assert hum == Hum({"main_force_N": 8.0, "aux_force_N": 8.0, "accel_m_s2": 0.3}, 50.0, (0.3, 0.1))
    assert hum.ratios == (1.0, 0.3, 0.1) and "qs_force_N" not in hum.amplitude  # drops only unless asked
    assert synth.parse_hum("60:qs_force_N=2").frequency_hz == 60.0 and synth.parse_hum("none") is None
    assert synth.parse_pink("force_N=3,stroke_m=1e-5") == {"main_force_N": 3.0, "aux_force_N": 3.0, "stroke_m": 1e-5}
    off = synth.parse_offsets("random")
    assert off.mode == "per-test" and dict(off.values) == synth.DEFAULT_OFFSET_RMS
    off = synth.parse_offsets("random-same:stroke_m=2e-4,force_N=0")
    assert off.mode == "same" and off.values["stroke_m"] == 2e-4 and off.values["aux_force_N"] == 0.0
    assert off.values["accel_m_s2"] == synth.DEFAULT_OFFSET_RMS["accel_m_s2"]  # the rest keep their defaults
    off = synth.parse_offsets("stroke_m=1e-4,main_force_N_2=-30,force_N_3=5")
    assert off.mode == "fixed" and dict(off.values) == {"stroke_m": 1e-4, "main_force_N_2": -30.0, "main_force_N_3": 5.0,
                                                        "aux_force_N_3": 5.0}
    assert off.value("stroke_m", 4, "drop-c1", 0) == 1e-4 and off.value("main_force_N", 2, "drop-c1", 0) == -30.0
    assert off.value("main_force_N", 1, "drop-c1", 0) == 0.0 and off.value("qs_force_N", 3, "qs-d3", 0) == 0.0
    gains = synth.parse_gains("random")
    assert gains.mode == "same" and dict(gains.values) == synth.DEFAULT_GAIN_RMS  # a calibration: same in every test
    assert synth.parse_gains("random-per-test:force_N=0.02").values["main_force_N"] == 0.02
    gains = synth.parse_gains("force_N=1.01,qs_force_N_3=0.995")
    assert gains.value("aux_force_N", 2, "drop-c2", 0) == 1.01 and gains.value("qs_force_N", 3, "qs-d3", 0) == 0.995
    assert gains.value("qs_force_N", 1, "qs-d1", 0) == 1.0
    assert synth.parse_model_form("smoothing=3,rtol=1e-5") == ModelForm(3.0, 1e-5, None)
    assert synth.parse_model_form("none") is None and not ModelForm().active
    assert synth.parse_sensor_errors() is None and synth.parse_sensor_errors(drift="none", offsets="") is None
    assert synth.parse_sensor_errors(gains="random").gains.mode == "same"


@pytest.mark.parametrize("parse, flag, text, needle", [
    (synth.parse_drift, "--drift", "stroke_m=2e-5", "RMS@CORRELATION_TIME_S"),
    (synth.parse_drift, "--drift", "stroke_m=2e-5@0", "must be > 0"),
    (synth.parse_drift, "--drift", "stroke_m=-1@0.2", "must be >= 0"),
    (synth.parse_drift, "--drift", "strok_m=1@0.2", "unknown channel key 'strok_m'"),
    (synth.parse_drift, "--drift", "qs_stroke_m=1e-5@1", "unknown channel key 'qs_stroke_m'"),
    (synth.parse_drift, "--drift", "stroke_m=abc@1", "'abc' is not a number"),
    (synth.parse_hum, "--hum", "force_N=8", "FREQUENCY_HZ:KEY=AMPLITUDE"),
    (synth.parse_hum, "--hum", "fifty:force_N=8", "'fifty' is not a number"),
    (synth.parse_hum, "--hum", "-50:force_N=8", "must be > 0"),
    (synth.parse_hum, "--hum", "50:force_N=nan", "not a finite number"),
    (synth.parse_hum, "--hum", "50:force_N=8:harm=0.3", "harmonics=RATIO"),
    (synth.parse_hum, "--hum", "50:force_N=8:harmonics=0.3,-1", "must be >= 0"),
    (synth.parse_hum, "--hum", "1000:force_N=8:harmonics=0.3,0.1", "Nyquist"),
    (synth.parse_pink, "--pink", "force_N", "KEY=RMS"),
    (synth.parse_pink, "--pink", "force_N=-3", "must be >= 0"),
    (synth.parse_offsets, "--offsets", "randm", "KEY=VALUE"),
    (synth.parse_offsets, "--offsets", "random-each", "random, random-per-test or random-same"),
    (synth.parse_offsets, "--offsets", "random:stroke_m_2=1e-4", "unknown channel key 'stroke_m_2'"),
    (synth.parse_offsets, "--offsets", "accel_m_s2_1=0.1", "unknown channel key 'accel_m_s2_1'"),
    (synth.parse_offsets, "--offsets", "stroke_m=-2e-3", "-1 mm"),
    (synth.parse_offsets, "--offsets", "main_force_N_0=3", "unknown channel key 'main_force_N_0'"),
    (synth.parse_gains, "--gains", "stroke_m=1.01", "unknown channel key 'stroke_m'"),
    (synth.parse_gains, "--gains", "force_N=0", "a gain must be > 0"),
    (synth.parse_gains, "--gains", "random:force_N=0.5", "at most 0.2"),
    (synth.parse_model_form, "--model-form", "smoothing=0", "must be > 0"),
    (synth.parse_model_form, "--model-form", "rtol=2", "must be in (0, 1)"),
    (synth.parse_model_form, "--model-form", "smooth=3", "unknown key 'smooth'"),
])
def test_bad_option_strings_are_refused_naming_flag_and_value(parse, flag, text, needle):
    """A bad option string raises LsdjaxError that starts with the flag and the string and says why."""
    with pytest.raises(LsdjaxError) as err:
        parse(text)
    msg = str(err.value)
    assert msg.startswith(f"{flag} {text!r}") and needle in msg, msg


@pytest.mark.parametrize("args, needle", [
    (["--drift", "stroke_m=1e-5"], "--drift 'stroke_m=1e-5'"),
    (["--hum", "50:vibration=3"], "--hum '50:vibration=3'"),
    (["--pink", "force_N=x"], "--pink 'force_N=x'"),
    (["--offsets", "stroke_m=-0.01"], "--offsets 'stroke_m=-0.01'"),
    (["--gains", "force_N=-1"], "--gains 'force_N=-1'"),
    (["--model-form", "rtol=0"], "--model-form 'rtol=0'"),
], ids=["drift", "hum", "pink", "offsets", "gains", "model-form"])
def test_cli_refuses_bad_options_before_touching_anything(tmp_path, capsys, monkeypatch, args, needle):
    """The command line refuses a bad option with one line (exit 2) before simulating or creating --out."""
    def fail(*a, **k):
        """Stands in for simulate_campaign: fails the test if called."""
        raise AssertionError("simulated before refusing")

    monkeypatch.setattr(synth, "simulate_campaign", fail)
    assert synth.main(["--out", str(tmp_path / "new" / "c"), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "new").exists()


def test_dataclasses_check_their_values():
    """The dataclasses refuse bad modes, empty hum, bad drift values and wrong types; pairs become Drift."""
    with pytest.raises(LsdjaxError, match="mode 'daily'"):
        Offsets(mode="daily")
    with pytest.raises(LsdjaxError, match="name at least one channel"):
        Hum({})
    with pytest.raises(LsdjaxError, match="drift stroke_m: expected Drift"):
        SensorErrors(drift={"stroke_m": 1e-5})
    with pytest.raises(LsdjaxError, match="expected Offsets"):
        SensorErrors(offsets=Gains())
    assert SensorErrors(drift={"force_N": (1.0, 0.1)}).drift["aux_force_N"] == Drift(1.0, 0.1)
    assert not SensorErrors().active and SensorErrors(pink={"stroke_m": 1e-6}).active


# ------------------------------------------------------------------ what is applied is what is recorded


def test_offsets_and_gains_in_the_data_are_the_recorded_ones(clean):
    """measured == gain * true + offset, bit for bit, with every value from the record; per-test
    offsets differ between the drops, the 'same' gains do not; the strokes and accel get no gain."""
    noisy, rec = synth.add_sensor_errors(clean, SensorErrors(offsets=Offsets("per-test"), gains=Gains("same")), seed=4)
    assert rec["offsets"]["mode"] == "per-test" and rec["gains"]["mode"] == "same"
    for t0, t1 in zip(clean, noisy):
        off, gain = rec["offsets"]["applied"][t0.id], rec["gains"]["applied"][t0.id]
        before, after = _columns(t0), _columns(t1)
        assert sorted(off) == sorted(before) and sorted(gain) == sorted(c for c in before if "force_N" in c)
        for col, x in before.items():
            expect = (gain[col] * x if col in gain else x) + off[col]
            assert np.array_equal(after[col], expect), (t0.id, col)
            assert off[col] != 0.0
    a, b = rec["offsets"]["applied"]["drop-c1"], rec["offsets"]["applied"]["drop-c2"]
    assert all(a[c] != b[c] for c in a)
    assert rec["gains"]["applied"]["drop-c1"] == rec["gains"]["applied"]["drop-c2"]
    g = np.array(list(rec["gains"]["applied"]["drop-c1"].values()))
    assert np.all(np.abs(g - 1.0) < 0.05) and np.std(g) > 1e-4


def test_same_offsets_and_fixed_values(clean):
    """'same' offsets repeat across tests; fixed values apply per channel and per leg, neutral elsewhere."""
    _, rec = synth.add_sensor_errors(clean, SensorErrors(offsets=Offsets("same")), seed=4)
    assert rec["offsets"]["applied"]["drop-c1"] == rec["offsets"]["applied"]["drop-c2"]
    fixed = SensorErrors(offsets=Offsets("fixed", {"stroke_m": 1e-4, "main_force_N_2": -30.0}),
                         gains=Gains("fixed", {"force_N": 1.02}))
    noisy, rec = synth.add_sensor_errors(clean, fixed, seed=4)
    assert rec["offsets"]["applied"]["drop-c2"] == {
        "stroke_m_1": 1e-4, "stroke_m_2": 1e-4, "main_force_N_1": 0.0, "main_force_N_2": -30.0,
        "aux_force_N_1": 0.0, "aux_force_N_2": 0.0, "accel_m_s2": 0.0}
    assert rec["offsets"]["applied"]["qs-d1"] == {"stroke_m": 0.0, "force_N": 0.0}
    assert rec["gains"]["applied"]["qs-d2"] == {"force_N": 1.0}  # force_N names the drops' main and aux channels
    assert np.array_equal(noisy[1].main_force_N[2], 1.02 * clean[1].main_force_N[2] + -30.0)


def test_a_campaign_with_offsets_and_gains_differs_from_one_without_by_the_recorded_values(tmp_path, canned, clean):
    """Through make_campaign and the files: with no white noise the data are gain * true + offset as
    truth.toml records them; the description says so; a stroke pushed below -1 mm is refused."""
    out = synth.make_campaign(tmp_path / "c", seed=3, noise=NO_NOISE,
                              sensors=SensorErrors(offsets=Offsets(), gains=Gains("per-test")))
    ds, truth = load_dataset(out), load_truth(out)
    assert "transducer zero offsets (drawn per test)" in ds.description and ds.description.startswith("SYNTHETIC")
    assert "force transducer gain errors (drawn per test)" in ds.description and "model-form" not in ds.description
    sens = truth["sensors"]
    assert sens["model"] == synth.SENSOR_MODEL and truth["noise_rms"] == NO_NOISE and "model_form" not in truth
    for t in clean:
        off, gain = sens["offsets"]["applied"][t.id], sens["gains"]["applied"][t.id]
        for col, x in _columns(t).items():
            expect = (gain[col] * x if col in gain else x) + off[col]
            assert np.array_equal(_columns(ds.get(t.id))[col], expect), (t.id, col)
    assert sens["gains"]["applied"]["drop-c1"] != sens["gains"]["applied"]["drop-c2"]
    with pytest.raises(LsdjaxError, match=r"--offsets: test drop-c1 column stroke_m_\d reaches a stroke of .* below the "
                                          "format's -1 mm limit"):
        synth.make_campaign(tmp_path / "low", seed=3, sensors=SensorErrors(offsets=Offsets("fixed", {"stroke_m": -9.5e-4})))
    with pytest.raises(LsdjaxError, match=r"--offsets / --gains: test drop-c1 column main_force_N_1 reaches a force of .* 1 MN"):
        huge = SensorErrors(offsets=Offsets("fixed", {"force_N": 2e6}), gains=Gains())
        synth.make_campaign(tmp_path / "low", seed=3, sensors=huge)
    assert not (tmp_path / "low").exists()


def test_real_campaigns_with_and_without_offsets_and_gains_differ_by_the_recorded_values(tmp_path):
    """Two simulated campaigns (no white noise), one with per-test offsets and same gains: every
    column of the one is gain * (the other's) + offset, bit for bit, with truth.toml's values."""
    plain = load_dataset(synth.make_campaign(tmp_path / "plain", seed=21, noise=NO_NOISE))
    out = synth.make_campaign(tmp_path / "err", seed=21, noise=NO_NOISE, sensors=SensorErrors(offsets=Offsets(), gains=Gains()))
    errs, sens = load_dataset(out), load_truth(out)["sensors"]
    assert sorted(sens["offsets"]["applied"]) == sorted(t.id for t in plain.tests)
    for t in plain.tests:
        off, gain = sens["offsets"]["applied"][t.id], sens["gains"]["applied"].get(t.id, {})
        for col, x in _columns(t).items():
            assert np.array_equal(_columns(errs.get(t.id))[col], (gain[col] * x if col in gain else x) + off[col]), (t.id, col)


def test_options_off_leave_the_campaign_byte_identical_and_white_noise_unchanged(tmp_path, canned, clean):
    """Options that are off change no byte; with one offset, the white noise is still the same draw."""
    plain = synth.make_campaign(tmp_path / "plain", seed=7)
    off = synth.make_campaign(tmp_path / "off", seed=7, sensors=SensorErrors(), model_form=ModelForm())
    assert _digest(plain) == _digest(off) and canned["solver"] is None
    assert "sensors" not in load_truth(plain) and "It carries" not in load_dataset(plain).description
    shifted = synth.make_campaign(tmp_path / "shifted", seed=7, sensors=SensorErrors(offsets=Offsets("fixed", {"force_N": 25.0})))
    a, b = load_dataset(plain).get("drop-c1"), load_dataset(shifted).get("drop-c1")
    np.testing.assert_allclose(b.main_force_N[1] - a.main_force_N[1], 25.0, rtol=0, atol=1e-9)  # the same white noise
    np.testing.assert_array_equal(b.stroke_m[2], a.stroke_m[2])  # a channel without an error keeps its bytes


# ------------------------------------------------------------------ coloured noise


def _acf(x, lag):
    """Sample autocorrelation of a zero-mean series at ``lag`` samples."""
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_ar1_drift_has_the_requested_rms_and_correlation():
    """n = 400000 samples at dt = 1 ms, correlation time 50 ms (phi = exp(-0.02)): the sample rms
    within 5 standard deviations of the estimator (var(s^2) = 2 s^4 (1 + phi^2) / (N (1 - phi^2))),
    the autocorrelation at lags 1 and 50 within 5 Bartlett standard deviations of phi^k."""
    n, dt, rms, tau = 400_000, 1e-3, 3.0, 0.05
    x = synth.ar1_drift(n, dt, rms, tau, np.random.Generator(np.random.PCG64(12)))
    phi = math.exp(-dt / tau)
    sd_rel_var = math.sqrt(2.0 * (1 + phi**2) / (n * (1 - phi**2)))
    assert np.sqrt(np.mean(x**2)) == pytest.approx(rms, rel=5 * 0.5 * sd_rel_var)  # ~1.1 % at 5 sd
    for k in (1, 50):
        sd = math.sqrt(((1 + phi**2) * (1 - phi ** (2 * k)) / (1 - phi**2) - 2 * k * phi ** (2 * k)) / n)
        assert _acf(x, k) == pytest.approx(phi**k, abs=5 * sd), k
    assert _acf(x, 50) == pytest.approx(math.exp(-1.0), abs=0.02)  # correlation exp(-1) one correlation time apart


def test_ar1_drift_starts_stationary():
    """Across 4000 seeds, the first and the 20th sample both have variance rms^2 (5 sd: 11 %)."""
    first = np.array([synth.ar1_drift(20, 1e-3, 2.0, 0.5, np.random.Generator(np.random.PCG64(s)))[[0, 19]] for s in range(4000)])
    assert np.mean(first**2, axis=0) == pytest.approx([4.0, 4.0], rel=5 * math.sqrt(2 / 4000))


def test_drift_on_a_channel_is_the_documented_stream_and_is_recorded(clean):
    """Drift on stroke_m is the AR(1) series of the documented PCG64 stream; its phi is recorded; other channels untouched."""
    sens = SensorErrors(drift={"stroke_m": (2e-5, 0.2)})
    noisy, rec = synth.add_sensor_errors(clean, sens, seed=5)
    assert rec["drift"] == {"stroke_m": {"rms": 2e-5, "correlation_time_s": 0.2,
                                         "phi": {"drop-c1": math.exp(-2e-4 / 0.2), "drop-c2": math.exp(-2e-4 / 0.2)}}}
    rng = np.random.Generator(np.random.PCG64([5, 11, synth.CHANNELS.index("stroke_m"), 2, zlib.crc32(b"drop-c2")]))
    expect = synth.ar1_drift(2501, 2e-4, 2e-5, 0.2, rng)
    np.testing.assert_allclose(noisy[1].stroke_m[2] - clean[1].stroke_m[2], expect, rtol=0, atol=1e-17)
    np.testing.assert_array_equal(noisy[1].main_force_N[1], clean[1].main_force_N[1])
    np.testing.assert_array_equal(noisy[2].force_N, clean[2].force_N)  # qs_force_N not named


def _amplitude_at(x, rate_hz, f_hz):
    """Single-sided amplitude of ``x`` at ``f_hz`` and the frequency of the spectrum's peak."""
    spec = 2.0 * np.abs(np.fft.rfft(x)) / len(x)
    return spec[int(round(f_hz * len(x) / rate_hz))], np.fft.rfftfreq(len(x), 1.0 / rate_hz)[np.argmax(spec)]


@pytest.mark.parametrize("freq", [50.0, 60.0])
def test_hum_is_at_the_requested_frequency_with_its_harmonics(clean, freq):
    """Hum at 50 or 60 Hz: the FFT peak and amplitude of the fundamental and harmonics, phases per test and leg."""
    hum = Hum({"main_force_N": 8.0, "accel_m_s2": 0.3}, freq, (0.3, 0.1))
    noisy, rec = synth.add_sensor_errors(clean, SensorErrors(hum=hum), seed=6)
    d = (noisy[0].main_force_N[2] - clean[0].main_force_N[2])[:-1]  # 2500 samples: 2 Hz bins, the hum on bins
    amp, peak = _amplitude_at(d, 5000.0, freq)
    assert peak == pytest.approx(freq) and amp == pytest.approx(8.0, rel=1e-9)
    for j, r in ((2, 0.3), (3, 0.1)):
        assert _amplitude_at(d, 5000.0, j * freq)[0] == pytest.approx(8.0 * r, rel=1e-9)
    assert np.sqrt(np.mean(d**2)) == pytest.approx(8.0 * math.sqrt((1 + 0.3**2 + 0.1**2) / 2), rel=1e-9)
    accel = (noisy[1].accel_m_s2 - clean[1].accel_m_s2)[:-1]
    assert _amplitude_at(accel, 5000.0, freq) == (pytest.approx(0.3, rel=1e-9), pytest.approx(freq))
    ph = rec["hum"]["phase_rad"]
    assert sorted(ph) == ["drop-c1", "drop-c2"] and len(ph["drop-c1"]["main_force_N_1"]) == 3  # drops only unless asked
    assert ph["drop-c1"]["main_force_N_1"] != ph["drop-c1"]["main_force_N_2"] != ph["drop-c2"]["main_force_N_2"]
    np.testing.assert_array_equal(noisy[2].force_N, clean[2].force_N)
    assert "quasi_static_alias_hz" not in rec["hum"]


def test_hum_on_the_quasi_static_force_aliases_as_documented(clean):
    """Sampled at 30 Hz, 50 Hz hum appears at 10 Hz with its amplitude, 60 Hz as a constant A sin(phase)."""
    noisy, rec = synth.add_sensor_errors(clean, SensorErrors(hum=Hum({"qs_force_N": 2.0}, 50.0)), seed=6)
    d = (noisy[2].force_N - clean[2].force_N)[:-1]
    assert _amplitude_at(d, 30.0, 10.0) == (pytest.approx(2.0, rel=1e-6), pytest.approx(10.0))
    assert rec["hum"]["quasi_static_alias_hz"] == {"30": [10.0]}
    noisy, rec = synth.add_sensor_errors(clean, SensorErrors(hum=Hum({"qs_force_N": 2.0}, 60.0)), seed=6)
    d = noisy[3].force_N - clean[3].force_N
    phase = rec["hum"]["phase_rad"]["qs-d2"]["force_N"][0]
    np.testing.assert_allclose(d, 2.0 * math.sin(phase), atol=1e-9)
    assert rec["hum"]["quasi_static_alias_hz"] == {"30": [0.0]}


def test_pink_noise_has_its_rms_and_a_one_over_f_spectrum(clean):
    """rms exact; the periodogram's log-log slope over 1e-3..0.4 cycles/sample is -1 within 0.05."""
    x = synth.pink_noise(2**16, 1.5, np.random.Generator(np.random.PCG64(3)))
    assert np.sqrt(np.mean(x**2)) == pytest.approx(1.5, rel=1e-12) and abs(np.mean(x)) < 1e-12
    p = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x))
    band = (f > 1e-3) & (f < 0.4)
    slope = np.polyfit(np.log(f[band]), np.log(p[band]), 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.05)
    noisy, rec = synth.add_sensor_errors(clean, SensorErrors(pink={"qs_force_N": 0.7}), seed=8)
    d = noisy[3].force_N - clean[3].force_N
    assert np.sqrt(np.mean(d**2)) == pytest.approx(0.7, rel=1e-9) and rec["pink"]["rms"] == {"qs_force_N": 0.7}


def test_sensor_errors_are_deterministic_and_each_stream_is_its_own(clean):
    """Same seed, same records and record; another seed differs; one channel's draws ignore other options."""
    all_of_it = SensorErrors(drift={"stroke_m": (2e-5, 0.2), "qs_force_N": (2.0, 5.0)}, hum=Hum({"force_N": 8.0}, 50.0, (0.3,)),
                             pink={"accel_m_s2": 0.1}, offsets=Offsets(), gains=Gains())
    a, ra = synth.add_sensor_errors(clean, all_of_it, seed=9)
    b, rb = synth.add_sensor_errors(clean, all_of_it, seed=9)
    c, _ = synth.add_sensor_errors(clean, all_of_it, seed=10)
    assert ra == rb and all(x == y for x, y in zip(a, b))  # value equality of every channel, bit for bit
    assert not np.array_equal(a[0].stroke_m[1], c[0].stroke_m[1])
    drift_only, _ = synth.add_sensor_errors(clean, SensorErrors(drift={"stroke_m": (2e-5, 0.2)}), seed=9)
    more, _ = synth.add_sensor_errors(clean, SensorErrors(drift={"stroke_m": (2e-5, 0.2)}, pink={"force_N": 3.0}), seed=9)
    assert np.array_equal(drift_only[0].stroke_m[1], more[0].stroke_m[1])  # another channel's option draws nothing here


# ------------------------------------------------------------------ model form


def test_model_form_settings_and_record(pset):
    """ModelForm scales the widths only, sets the drops' tolerances and records what it did."""
    mf = ModelForm(smoothing_factor=3.0, rtol=1e-5)
    s = mf.smoothing(pset)
    assert s["contact_width_m"] == pytest.approx(3.0 * float(pset.smoothing.contact_width_m))
    assert s["minimum_pressure_Pa"] == float(pset.smoothing.minimum_pressure_Pa)  # a floor, not a width
    assert float(mf.apply(pset).smoothing.flow_width_m3_s) == pytest.approx(3e-9)
    assert (mf.solver().rtol, mf.solver().atol, mf.solver().solver) == (1e-5, 1e-8, "tsit5")
    rec = mf.record(pset)
    assert rec["smoothing_factor"] == 3.0 and rec["drop_solver"]["rtol"] == 1e-5 and rec["smoothing"] == s
    assert mf.words() == ("Its truth was simulated with a model-form perturbation (smoothing widths x3, drop solver rtol 1e-05), "
                          "recorded in truth.toml [model_form].")


def test_model_form_reaches_the_simulation_and_truth(tmp_path, canned, pset):
    """make_campaign simulates with the perturbed set and solver, records both, and keeps the nominal [parameters]."""
    out = synth.make_campaign(tmp_path / "mf", seed=2, model_form=ModelForm(smoothing_factor=2.0, atol=1e-7))
    assert canned["solver"].atol == 1e-7 and float(canned["pset"].smoothing.strut_width_m) == pytest.approx(2e-6)
    truth = tomllib.loads((out / "truth.toml").read_text())
    assert truth["model_form"]["smoothing"]["strut_width_m"] == pytest.approx(2e-6)
    assert truth["parameters"]["lsdjax"]["smoothing"]["strut_width_m"] == pytest.approx(1e-6)  # the nominal set
    assert "model-form perturbation (smoothing widths x2, drop solver atol 1e-07)" in load_dataset(out).description


@pytest.mark.slow
def test_model_form_changes_the_simulated_truth_slightly(pset, clean):
    """Smoothing widths x10 and drop rtol 1e-4 (measured: stroke 0.08 %, main force 1.5 % of its range at
    most, pointwise, near touchdown): the drops move a little; the quasi-static force moves with the
    smoothing only (its solver is fixed)."""
    mf = ModelForm(smoothing_factor=10.0, rtol=1e-4)
    other, _ = synth.simulate_campaign(mf.apply(pset), [1, 2], conditions=(1,), quasi_static=True, solver=mf.solver())
    for name, most in (("stroke_m", 2e-3), ("main_force_N", 3e-2)):
        a, b = getattr(clean[0], name)[1], getattr(other[0], name)[1]
        rel = np.max(np.abs(a - b)) / np.ptp(a)
        assert 1e-5 < rel < most, (name, rel)
    a, b = clean[2].force_N, other[1].force_N
    assert 1e-5 < np.max(np.abs(a - b)) / np.ptp(a) < 3e-3


# ------------------------------------------------------------------ the command line


@pytest.mark.slow
def test_cli_same_seed_same_bytes_with_every_option(tmp_path):
    """The CLI with every option: same seed same bytes, another seed other bytes; truth and description say what it carries."""
    opts = ["--drift", "stroke_m=2e-5@0.2,force_N=5@0.1", "--hum", "50:force_N=8,accel_m_s2=0.3:harmonics=0.3,0.1",
            "--pink", "force_N=3", "--offsets", "random", "--gains", "random", "--model-form", "smoothing=3"]
    digests = []
    for name, seed in (("a", "4"), ("b", "4"), ("c", "5")):
        r = subprocess.run([sys.executable, "-m", "lsdjax.synth", "--out", str(tmp_path / name), "--seed", seed, *opts],
                           capture_output=True, text=True, cwd=ROOT, timeout=600)
        assert r.returncode == 0, r.stderr
        digests.append(_digest(tmp_path / name))
    assert digests[0] == digests[1] and digests[0]["drop_c1.csv"] != digests[2]["drop_c1.csv"]
    truth = load_truth(tmp_path / "a")
    assert sorted(truth["sensors"]) == ["drift", "gains", "hum", "model", "offsets", "pink"]
    assert truth["model_form"]["smoothing_factor"] == 3.0 and truth["seed"] == 4
    desc = load_dataset(tmp_path / "a").description
    assert desc.startswith("SYNTHETIC") and "mains hum at 50 Hz" in desc and "pink (1/f) noise" in desc
