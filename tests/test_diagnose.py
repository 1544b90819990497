"""`python -m lsdjax.diagnose`: the concealed main-body flexibility of the bundled campaign is found,
modelled and its parameters recovered; a campaign without it is answered "none"; interface and errors.

The full catalogue takes minutes per campaign (benchmarks/RESULTS.md has the timed run and the
confusion matrix); here two candidates keep the suite short while running the loop (locate,
batched fits, held-out prediction, criterion, report).  The baseline damper parameters come
from the suite's one ``lsdjax.fit`` run of the bundled campaign (``--baseline``; the
diagnosis runs the same stages itself without it), for both campaigns: the null campaign
records the same four dampers.
"""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from lsdjax.catalogue import CATALOGUE
from lsdjax.data import load_truth
from lsdjax.diagnose.__main__ import main
from lsdjax.synth import make_campaign

# a full fit or diagnosis each: CI runs them, the fast tier (-m "not slow") skips them
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ROOT / "data" / "synthetic-campaign"
EFFECTS = "body_flexibility,strut_compliance"
# the null campaign is tested for the same candidates: its records have the bundled campaign's shapes
# (the whitening filters are padded to one length), so its fits reuse the programs compiled for the
# bundled one; the candidate that carries the quasi-static tests along is tested in tests/test_carry.py
NULL_EFFECTS = EFFECTS
FAST = ["--max-iterations", "6"]  # the fits converge in about 6 iterations here (the default 10 is for harder campaigns)


@pytest.fixture(scope="module")
def baseline(fitted):
    return str(fitted[0] / "params.toml")


@pytest.fixture(scope="module")
def bundled(tmp_path_factory, baseline):
    out = tmp_path_factory.mktemp("diag_bundled")
    assert main(["--out", str(out), "--effects", EFFECTS, "--baseline", baseline, *FAST]) == 0
    return out


# the null campaign is a recording lsdjax would not make itself: drift, hum and pink noise on the drop channels,
# a zero offset on every drop series and a 1 % gain error on every force transducer (the quasi-static tests clean)
NULL_SENSORS = dict(drift="stroke_m=2e-5@0.2,force_N=5@0.1,accel_m_s2=0.2@0.1",
                    hum="50:force_N=8,accel_m_s2=0.3:harmonics=0.3,0.1", pink="force_N=3",
                    offsets="random:qs_stroke_m=0,qs_force_N=0", gains="random:qs_force_N=0")


@pytest.fixture(scope="module")
def null_data(tmp_path_factory):
    from lsdjax.synth import parse_sensor_errors

    return make_campaign(tmp_path_factory.mktemp("null") / "campaign", seed=5, sensors=parse_sensor_errors(**NULL_SENSORS))


@pytest.fixture(scope="module")
def null(tmp_path_factory, baseline, null_data):
    data = null_data
    out = tmp_path_factory.mktemp("diag_null")
    assert main(["--data", str(data), "--out", str(out), "--effects", NULL_EFFECTS, "--baseline", baseline, *FAST]) == 0
    return out


def _doc(out):
    return tomllib.loads((out / "diagnosis.toml").read_text())


def test_bundled_campaign_finds_body_flexibility(bundled):
    doc = _doc(bundled)
    assert doc["finding"] == "body_flexibility"
    labels = [r["label"] for r in doc["ranking"]]
    assert labels[0] == "baseline" and set(labels[1:]) == set(EFFECTS.split(","))
    assert labels[1] == "body_flexibility" and doc["ranking"][1]["significant"]
    # parameters recovered (the diagnosis never reads truth.toml; the test does)
    truth = {e["name"]: e["parameters"] for e in load_truth(BUNDLED)["effects"]}["body_flexibility"]
    got = doc["model"]["parameters"]
    for p in ("mass_fraction", "frequency_hz", "damping_ratio"):
        assert got[f"body_flexibility.{p}"] == pytest.approx(truth[p], rel=0.05), p
    # the fit improves: chi2 per sample near 1 (the noise floor), Table 6 RRMS of the acceleration falls
    assert doc["ranking"][1]["chi2_per_sample"] < 1.1 < doc["ranking"][0]["chi2_per_sample"]
    for c in ("c1", "c2"):
        assert doc["rrms_after"][c]["accel_m_s2"] < 0.6 * doc["rrms_before"][c]["accel_m_s2"]
    assert all(v > 0.1 for k, v in doc["ranking"][1].items() if k.startswith("heldout_gain"))
    # held-out per channel: a body mode is acceleration-led, so the predicted acceleration gains most
    for key in ("c1_to_c2", "c2_to_c1"):
        per = doc["ranking"][1][f"heldout_by_channel_{key}"]
        assert set(per) == {"stroke_m", "main_force_N", "aux_force_N", "accel_m_s2"}
        assert per["accel_m_s2"] == max(per.values()) and per["accel_m_s2"] > 0.5
    # located: the acceleration residual carries the mode's frequency
    assert any("accel_m_s2" in s and "Hz" in s for s in doc["located"]["findings"])


def test_improved_params_carry_the_effect(bundled):
    """params.toml is the improved model: its damper sets (the Cd scale folded in) and the effect
    at its fitted values, which lsdjax.simulate --config simulates (tests/test_params.py)."""
    from lsdjax.catalogue import effects_of
    from lsdjax.params import load_parameter_set

    got = effects_of(load_parameter_set(bundled / "params.toml"))
    model = _doc(bundled)["model"]["parameters"]
    assert got == {"body_flexibility": {p: model[f"body_flexibility.{p}"] for p in CATALOGUE["body_flexibility"].fit}}
    assert effects_of(load_parameter_set(bundled / "baseline_params.toml")) == {}


def test_report_and_figures(bundled):
    text = (bundled / "report.md").read_text()
    assert "**body_flexibility**" in text and "Candidate ranking" in text and "Table 6" in text
    # what was tested, in the report and the file (once shadowed by the found effects' table: "1 candidate")
    assert _doc(bundled)["effects_tested"] == EFFECTS.split(",")
    assert f"{len(EFFECTS.split(','))} candidate effects tested" in text
    for png in ("mismatch_map.png", "residual_spectra.png", "overlays.png"):
        assert (bundled / png).stat().st_size > 10_000
    # the --baseline file is an lsdjax.fit output with standard errors: they are propagated into the effect's
    n = [int(x.split("(")[1].split()[0]) for x in _doc(bundled)["notes"] if "own errors propagated" in x]
    assert n and n[0] >= 4
    # with their correlation within each damper, which the file carries too ([lsdjax.correlation.damper_N])
    assert any("with their correlation within each damper" in x for x in _doc(bundled)["notes"])


def test_null_campaign_answers_none(null):
    doc = _doc(null)
    assert doc["finding"] == "none"
    assert not any(r["significant"] for r in doc["ranking"])
    # coloured noise whitened, offsets and gains profiled: the paper's model is at the noise floor
    assert doc["ranking"][0]["chi2_per_sample"] < 1.1
    assert "unexplained" not in doc or not doc["unexplained"]["significant"]
    assert "No missing physics found" in (null / "report.md").read_text()
    assert {r["label"] for r in doc["ranking"]} == {"baseline", *NULL_EFFECTS.split(",")}


def test_resume_reuses_checkpoints(bundled, baseline, capsys):
    """Finished stages are loaded; a stage whose result is missing continues its batched fit
    from the last iteration checkpointed (here its last: the same fits, no new iteration)."""
    before = (bundled / "diagnosis.toml").read_text()
    (bundled / ".checkpoints" / "screen.pkl").unlink()  # as if interrupted after the screen's last iteration
    assert main(["--out", str(bundled), "--effects", EFFECTS, "--resume", "--baseline", baseline, *FAST]) == 0
    err = capsys.readouterr().err
    assert "screen: continuing from iteration" in err and "heldout.fits: loaded from checkpoint" in err
    assert "errors: loaded from checkpoint" in err  # the standard errors are a stage of their own
    assert "units: loaded from checkpoint" in err  # so is the winner's consistency over conditions and dampers
    after = (bundled / "diagnosis.toml").read_text()
    assert tomllib.loads(after)["finding"] == tomllib.loads(before)["finding"]
    assert tomllib.loads(after)["ranking"] == tomllib.loads(before)["ranking"]


def test_list_prints_the_catalogue(capsys):
    assert main(["--list"]) == 0
    out = capsys.readouterr().out
    for name in CATALOGUE:
        assert f"{name}:" in out
    assert len(CATALOGUE) >= 12 and "signature:" in out


@pytest.mark.parametrize("argv, needle", [
    (["--effects", "warp_drive"], "warp_drive"),
    (["--data", "/nonexistent/campaign"], "nonexistent"),
    (["--max-iterations", "0"], "max-iterations"),
    (["--baseline", "/nonexistent/params.toml"], "nonexistent"),
])
def test_bad_input_is_named(argv, needle, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    assert needle in capsys.readouterr().err


def test_a_pairs_criterion_is_stated_against_the_papers_model_and_its_first_effect():
    """A pair's score holds its criterion against its first effect alone (the pair stage's reference);
    the report states it against the paper's model too (measured wrong before: a two-mode campaign's
    report gave the pair's -48,677 against the first mode as "against the paper's model")."""
    from types import SimpleNamespace

    from lsdjax.diagnose._report import criterion_line

    n = 65026
    base = SimpleNamespace(chi2=4.015 * n, k=0)
    single = SimpleNamespace(label="body_flexibility", chi2=1.74 * n, k=3, delta_bic=0.0)
    pair = SimpleNamespace(label="body_flexibility+second_body_mode", chi2=0.995 * n, k=6, delta_bic=-48677.0)
    total = (0.995 - 4.015) * n + 6 * np.log(n)
    line = criterion_line(base, pair, [single, pair], n)
    assert f"delta BIC {total:.0f} against the paper's model, -48677 against body_flexibility alone" in line
    assert "alone" not in criterion_line(base, single, [], n)


def test_null_campaign_transducer_errors_are_recovered_as_nuisances(null, null_data, tmp_path):
    """The zeros and gains the records carry against the diagnosis's profiled estimates: most within 2
    standard errors, none beyond 5.  A record's zero is the offset lsdjax.synth applied (truth.toml, never
    read by the diagnosis) plus the mean of the drift, hum and pink noise over that record: drift slower
    than the record is an offset to the data (docs/noise.md).  That mean is read off the same campaign
    made without them (the same seed draws the same white noise)."""
    from lsdjax.synth import parse_sensor_errors, series_mean_differences

    doc = _doc(null)
    applied = tomllib.loads((Path(null_data) / "truth.toml").read_text())["sensors"]
    plain = make_campaign(tmp_path / "plain", seed=5, sensors=parse_sensor_errors(offsets=NULL_SENSORS["offsets"],
                                                                               gains=NULL_SENSORS["gains"]))
    slow = series_mean_differences(null_data, plain)
    rows = doc["nuisances"]["baseline"]
    assert {r["channel"] for r in rows} == {"stroke_m", "main_force_N", "aux_force_N", "accel_m_s2"}
    z = []
    for r in rows:
        name = r["channel"] if r["channel"] == "accel_m_s2" else f"{r['channel']}_{r['leg']}"
        if "gain" in r:
            z.append((r["gain"] - applied["gains"]["applied"]["drop-c1"][name]) / r["gain_se"])
        else:
            zero = applied["offsets"]["applied"][r["test"]][name] + slow[r["test"]][name]
            z.append((r["offset"] - zero) / r["offset_se"])
    z = np.abs(np.asarray(z))
    assert len(z) == 2 * 13 + 8  # an offset per drop series, a gain per force transducer
    assert np.mean(z < 2) > 0.8 and np.max(z) < 5, np.round(z, 1)
    assert "Transducer nuisances and noise" in (null / "report.md").read_text()
    assert any(v["order"] > 0 for k, v in doc["noise"].items() if "force" in k)  # the hum and drift are modelled
