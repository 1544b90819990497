"""Synthetic campaigns: complete, seeded (same seed, same bytes), round trip through the loader."""

import hashlib
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from lsdjax import synth
from lsdjax.data import load_dataset, load_truth

from conftest import ROOT


def _digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "c"
    synth.make_campaign(out, seed=7)
    return out


def test_campaign_is_complete_and_labelled(campaign):
    ds = load_dataset(campaign)
    assert ds.synthetic and ds.description.startswith("SYNTHETIC")
    assert sorted(t.damper for t in ds.quasi_static()) == [1, 2, 3, 4]
    drops = {d.condition: d for d in ds.drops()}
    assert sorted(drops) == [1, 2]
    assert drops[1].drop_height_m == 0.04 and drops[2].drop_height_m == 0.10
    for d in drops.values():
        assert d.dampers == (1, 2, 3, 4) and d.missing_channels() == ()
        assert d.sample_rate_hz == 5000.0 and d.time_s[-1] == pytest.approx(0.5) and len(d.time_s) == 2501
    # each leg has its own damper: damper 4 (Cd 0.693) is softer at the orifice than damper 3 (Cd 0.637)
    assert np.min(drops[2].main_force_N[3]) < np.min(drops[2].main_force_N[4])


def test_noise_has_the_requested_rms(campaign):
    """Against the noise-free simulation, residual rms matches the defaults within 5 %."""
    ds = load_dataset(campaign)
    pset = synth.load_parameter_set(synth.default_config_path())
    clean, _ = synth.simulate_campaign(pset, [1, 2, 3, 4], conditions=(1,), quasi_static=False)
    noisy = {d.condition: d for d in ds.drops()}[1]
    r = noisy.stroke_m[2] - clean[0].stroke_m[2]
    assert np.sqrt(np.mean(r**2)) == pytest.approx(5e-5, rel=0.05)
    r = noisy.main_force_N[1] - clean[0].main_force_N[1]
    assert np.sqrt(np.mean(r**2)) == pytest.approx(10.0, rel=0.05)
    r = noisy.accel_m_s2 - clean[0].accel_m_s2
    assert np.sqrt(np.mean(r**2)) == pytest.approx(0.5, rel=0.05)


def test_truth_records_everything(campaign):
    truth = load_truth(campaign)
    assert truth["seed"] == 7
    assert truth["noise_rms"] == synth.DEFAULT_NOISE
    assert truth["parameters"]["damper"]["3"]["discharge_coefficient"] == pytest.approx(0.637)
    assert truth["parameters"]["lsdjax"]["damper_constants"]["orifice_area_m2"] == pytest.approx(18e-6)
    assert truth["effects"] == []


@pytest.mark.slow
def test_same_seed_same_bytes_different_seed_differs(campaign, tmp_path):
    again = tmp_path / "again"
    r = subprocess.run([sys.executable, "-m", "lsdjax.synth", "--out", str(again), "--seed", "7"], capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    assert _digest(again) == _digest(campaign)
    other = tmp_path / "other"
    synth.make_campaign(other, seed=8)
    assert _digest(other)["drop_c1.csv"] != _digest(campaign)["drop_c1.csv"]


def test_round_trip_through_the_loader(tmp_path):
    """What the synthesizer hands the writer is what the loader gives back, bit for bit."""
    from lsdjax.data import write_dataset

    pset = synth.load_parameter_set(synth.default_config_path())
    tests, _ = synth.simulate_campaign(pset, [1, 2], conditions=(2,), quasi_static=True)
    tests = synth.add_noise(tests, synth.DEFAULT_NOISE, 3)
    write_dataset(tmp_path / "rt", "rt", "SYNTHETIC round trip", tests, synthetic=True, extra_manifest={"generator": "test"})
    ds = load_dataset(tmp_path / "rt")
    assert ds.extra["generator"] == "test"
    for t in tests:
        back = ds.get(t.id)
        assert back == t  # value equality over every field and channel (arrays bit-exact)


def test_bad_noise_is_refused():
    with pytest.raises(synth.LsdjaxError, match="force_N"):
        synth.parse_noise("force_N=-1")
    with pytest.raises(synth.LsdjaxError, match="unknown|expected"):
        synth.parse_noise("vibration=3")
    assert synth.parse_noise("none")["stroke_m"] == 0.0


def test_bundled_campaign_is_the_documented_command():
    """data/synthetic-campaign was made by `python -m lsdjax.synth --out data/synthetic-campaign --seed 1`."""
    ds = load_dataset(ROOT / "data" / "synthetic-campaign")
    assert ds.synthetic
    truth = tomllib.loads((ROOT / "data" / "synthetic-campaign" / "truth.toml").read_text())
    assert truth["seed"] == 1 and truth["config"] == "paper.toml"


def test_an_effect_named_like_the_papers_replaces_it_in_place():
    """A test ground law named ``ground_contact`` takes the paper's contact's place (the friction after
    it sees its normal force); other added effects go after the paper's; a name given twice is refused."""
    from lsdjax.errors import LsdjaxError
    from lsdjax.physics import Effect
    from lsdjax.systems import Landing

    class Ground(Effect):
        name = "ground_contact"

        def __call__(self, ctx, state, params):
            return {"ground_normal_N": 0.0 * ctx["penetration_m"]}, state

    class Extra(Effect):
        name = "extra"

    base = Landing().effects
    out = synth._compose(base, (Extra(), Ground()))
    assert [e.name for e in out] == [e.name for e in base] + ["extra"]
    assert isinstance(out[[e.name for e in base].index("ground_contact")], Ground)
    assert synth._compose(base, ()) == tuple(base)
    with pytest.raises(LsdjaxError, match="named twice: extra"):
        synth._compose(base, (Extra(), Extra()))
