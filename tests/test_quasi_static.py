"""The reduced quasi-static model against the full damper model at 0.2 mm/s, and its loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax as L
from lsdjax.physics.wall_compliance import WallCompliance
from lsdjax.systems import triangle_stroke


WALL = L.DamperModel(effects=L.DamperModel().effects + (WallCompliance(wall_compliance_per_Pa=jnp.asarray(8.3e-11)),))


@pytest.mark.slow
@pytest.mark.parametrize("model", [L.DamperModel(), WALL], ids=["paper", "wall_compliance"])
def test_reduced_form_agrees_with_full_model(mean_params, qs_fn, model):
    """Full 6-state damper (orifice, inertance, two pressures; Kvaerno5) driven by the machine motion
    over the first compression and reversal (0-230 s) against the reduced form; the paper's model,
    and with an elastic steel cylinder wall (an addition; 8.3e-11 1/Pa, the Table 1 bore with a
    3 mm wall): the reduced form adds the wall's volume C (P - Patm), the full model its
    compliance in eq 10.

    Measured, paper's model: force RRMS 2.7e-4 (max 8.7 N of 8.4 kN, at the reversal where the
    cubic interpolation of the velocity step rounds the corner); the pressure difference across
    the orifice stays below 10 Pa.  With the wall, the full model leaves the wall's extra volume,
    a fraction ``c_w (P - Patm)`` of the chamber's, out of its fluid volume (as
    :mod:`lsdjax.physics.wall_compliance` says), so the two forms may differ by up to that
    fraction more.  Measured at 8.3e-11 1/Pa: force RRMS 1.2e-3; at the peak the wall lowers the
    force by 11 % (8429 -> 7492 N), the pressures differ by 0.15 % against ``c_w P`` = 0.34 %
    (at 5e-10 1/Pa: 0.42 % against 1.3 %).
    """
    tin = jnp.linspace(0.0, 230.0, 4601)
    s, v = triangle_stroke(tin)
    local = L.LocalDamper.from_samples(tin, s, v, model=model, quasi_static=True)
    ts = jnp.linspace(0.0, 230.0, 461)
    cfg = L.SolverConfig(solver="kvaerno5", rtol=1e-7, atol=1e-9, dt0=1e-4, max_steps=200_000)
    full = L.check(jax.jit(lambda p: L.solve(local, p, local.initial_state(p), 0.0, 230.0, ts, cfg))(mean_params), "full qs")
    qs = L.QuasiStatic(model=model)
    red = L.check(jax.jit(lambda p: L.solve(qs, p, qs.initial_state(p), 0.0, 230.0, ts, L.SolverConfig(dt0=1e-3, max_steps=100_000),
                                             jump_ts=qs.jump_times(1)))(mean_params), "reduced qs")
    a, b = np.asarray(full.outputs["damper_force_N"]), np.asarray(red.outputs["damper_force_N"])
    pa, pb = np.asarray(full.outputs["p1_Pa"]), np.asarray(red.outputs["p1_Pa"])
    i = int(np.argmax(b))
    omitted = float(model.effects[-1].wall_compliance_per_Pa) * pb[i] if model is WALL else 0.0  # the full model's c_w P
    assert np.sqrt(np.sum((a - b) ** 2) / np.sum(b**2)) < 1e-3 + omitted
    assert abs(pa[i] / pb[i] - 1.0) < 1e-3 + omitted
    assert np.max(np.abs(np.asarray(full.outputs["p1_Pa"] - full.outputs["p2_Pa"]))) < 20.0
    if model is WALL:  # and the wall acts: a softer liquid spring than the paper's rigid chambers
        assert b[i] < 0.95 * np.max(np.asarray(qs_fn(mean_params).outputs["damper_force_N"]))


def test_quasi_static_loop(mean_params, qs_fn):
    """Stiffening spring curve with a friction hysteresis loop of positive area."""
    sol = L.check(qs_fn(mean_params), "qs")
    s = np.asarray(sol.outputs["stroke_m"])
    f = np.asarray(sol.outputs["damper_force_N"])
    i = int(np.argmax(s))
    assert s[i] == np.max(s) and abs(s[i] - 0.038) < 1e-3
    # the slope grows with stroke (bulk modulus rising with pressure, eq 21)
    up = slice(0, i)
    ss, ff = s[up], f[up]
    slope_low = np.polyfit(ss[(ss > 0.010) & (ss < 0.015)], ff[(ss > 0.010) & (ss < 0.015)], 1)[0]
    slope_high = np.polyfit(ss[(ss > 0.030) & (ss < 0.035)], ff[(ss > 0.030) & (ss < 0.035)], 1)[0]
    assert slope_high > 1.1 * slope_low
    # net work over the closed cycle (compression positive force x stroke) is dissipated: > 0
    work = np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(s))
    assert work > 1.0
    assert 7000.0 < f[i] < 10000.0


@pytest.mark.slow  # one quasi-static solve compiled per damper-side candidate
def test_evaluates_names_the_effects_that_change_the_reduced_force(mean_params):
    """QuasiStatic.evaluates is True exactly for the damper-side catalogue effects that move the reduced
    model's force over the first 20 s of compression, each at the low end of its concealment range (air release
    at 0.1 1/s, where its states are not stiff): the others act through input ports this form does not evaluate.
    1 mN separates the two: a viscous seal of 300 N s/m adds 60 mN at 0.2 mm/s; the extra states of an
    effect that acts on nothing move the force by round-off of the steps (below 1 uN here)."""
    from lsdjax.catalogue import CATALOGUE

    ts = jnp.linspace(5.0, 20.0, 16)

    def force(model):
        qs = L.QuasiStatic(model=model)
        sol = L.check(L.solve(qs, mean_params, qs.initial_state(mean_params), 0.0, 20.0, ts,
                              L.SolverConfig(dt0=1e-3, max_steps=20_000)), "reduced qs")
        return np.asarray(sol.outputs["damper_force_N"])

    paper = force(L.DamperModel())
    damper_side = [c for c in CATALOGUE.values() if c.where == "damper"]
    assert {c.name for c in damper_side} >= {"air_release", "wall_compliance", "viscous_seal_friction"}
    for cand in damper_side:
        values = {p: lo for p, (lo, _) in cand.conceal.items()}
        if cand.name == "air_release":
            values["rate_per_s"] = 0.1
        effect = cand.make(values)
        moved = np.max(np.abs(force(L.DamperModel(effects=L.DamperModel().effects + (effect,))) - paper))
        assert L.QuasiStatic.evaluates(effect) == (moved > 1e-3), (cand.name, moved)


def test_the_diagnosis_checks_the_quasi_static_tests_only_for_effects_they_see(paper_set):
    """An air-release winner (its input ports act on nothing in the reduced form, and its states are stiff at
    the drops' rates: the check once reported chi2/N nan) gets no quasi-static check; a viscous seal gets one,
    with a finite chi-square either side."""
    from pathlib import Path

    from lsdjax.catalogue import CATALOGUE
    from lsdjax.data import load_dataset
    from lsdjax.diagnose import _problem as P
    from lsdjax.diagnose import _run
    from lsdjax.diagnose._select import MemberFit
    from lsdjax.params import IDENTIFIED

    dataset = load_dataset(Path(__file__).resolve().parents[1] / "data" / "synthetic-campaign")
    base = paper_set.parameters("mean")
    sets = {d: {k: float(getattr(p, k)) for k in IDENTIFIED} for d, p in paper_set.dampers.items()}

    def check(name, value):
        layout = P.Layout.of([name])
        theta = np.asarray(layout.neutral(), dtype=float)
        theta[layout.index(name, CATALOGUE[name].fit[0])] = value
        fit = MemberFit(name, (name,), 1, np.zeros(2), theta, 0.0, True, False, 1, np.zeros(1))
        return _run.quasi_static_check(dataset, sorted(sets), base, sets, sets, layout, fit)

    assert check("air_release", 107.0) == {}
    seal = check("viscous_seal_friction", 500.0)
    assert seal["effects"] == ["viscous_seal_friction"] and not seal["carried"]
    assert np.isfinite(seal["chi2_per_sample_before"]) and np.isfinite(seal["chi2_per_sample_after"])
    assert seal["chi2_per_sample_after"] != seal["chi2_per_sample_before"]
