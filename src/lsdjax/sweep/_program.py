"""The compiled landing program: one sample's landing and its loads, vmapped over a block.

Each sample starts ``GAP_M`` above the ground at its touchdown velocity and runs ``HORIZON_S``
with the full 3-DOF model, saved at ``SAVE_HZ``; its :data:`OUTPUTS` are reduced from the
saved series inside the program, so a block returns ``len(OUTPUTS)`` numbers a sample plus a
decimated force and stroke history.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

OUTPUTS = ("peak_main_force_N", "peak_aux_force_N", "max_stroke_m", "peak_accel_m_s2", "rebound_m", "cavitation", "bottomed_out")
CONTINUOUS = OUTPUTS[:5]  # the loads (positive reals: limits, log sensitivities); the last two are 0/1 flags
HORIZON_S = 0.35
SAVE_HZ = 2000.0
GAP_M = 1.0e-3
ENVELOPE_STRIDE = 4  # the kept time histories are saved every 4th step of the save grid (500 Hz)
_KEYS = ("stroke_m", "main_force_N", "aux_force_N", "accel_m_s2", "vapor1_m3", "vapor2_m3")  # the outputs reduced below
RTOL = 1e-5  # the solver's error on the statistics is < 1e-3 of their sampling error (benchmarks/RESULTS.md)


def _one_landing(landing, base, dvals, velocity, mass, forward_mode: bool = False, rtol: float = RTOL):
    """One sample: ``(outputs vector, ok, envelope series)``; ``dvals`` maps damper parameter names to scalars.

    ``ok`` is false where the solver failed or an output is not finite; ``forward_mode`` solves
    with the forward-mode adjoint (for ``jax.jacfwd`` through the solve).
    """
    import jax.numpy as jnp

    from ..params import DamperParams, VehicleParams
    from ..simulation import drop_channels
    from ..solver import SolverConfig, adjoint, succeeded
    from ..systems import max_stroke_m

    ts = jnp.linspace(0.0, HORIZON_S, int(HORIZON_S * SAVE_HZ) + 1)
    d = DamperParams(**{**{f.name: getattr(base.damper, f.name) for f in dataclasses.fields(DamperParams)}, **dvals})
    vfields = {f.name: getattr(base.vehicle, f.name) for f in dataclasses.fields(VehicleParams)}
    p = base.replace(damper=d, vehicle=VehicleParams(**{**vfields, "upper_mass_kg": mass}))
    # the one drop path, from t = 0 with the footpad GAP_M above the ground at the touchdown speed
    o, result = drop_channels(landing, p, GAP_M, None, ts, adjoint=adjoint("forward" if forward_mode else "reverse"), keys=_KEYS,
                              from_release=True, velocity_m_s=velocity,
                              config=SolverConfig(rtol=rtol, atol=rtol * 1e-2, max_steps=20_000))
    s = o["stroke_m"]
    i_max = jnp.argmax(s)
    after = jnp.where(jnp.arange(s.shape[0]) >= i_max, s, jnp.inf)  # the rebound is measured after the maximum stroke only
    outs = jnp.stack([
        -jnp.min(o["main_force_N"]), jnp.max(o["aux_force_N"]), jnp.max(s), jnp.max(o["accel_m_s2"]),
        s[i_max] - jnp.min(after),
        (jnp.max(jnp.maximum(o["vapor1_m3"], o["vapor2_m3"])) > 1e-9).astype(jnp.float64),
        (jnp.max(s) > max_stroke_m(p) - 1e-3).astype(jnp.float64),
    ])
    ok = succeeded(result) & jnp.all(jnp.isfinite(outs))
    return outs, ok, jnp.stack([o["main_force_N"][::ENVELOPE_STRIDE], s[::ENVELOPE_STRIDE]])


class _Constant:
    """A pytree as a hashable compile-time constant: equal when its structure and every leaf's
    dtype, shape and bytes are equal (the key is computed once, when made)."""

    def __init__(self, tree):
        import jax

        leaves, treedef = jax.tree_util.tree_flatten(tree)
        self.tree = tree
        arrays = [np.asarray(x) for x in leaves]
        self.key = (str(treedef),) + tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays)

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, _Constant) and self.key == other.key


@functools.lru_cache(maxsize=4)
def _batch_program(landing: _Constant, base: _Constant, rtol: float):
    """jit(vmap) over samples of one parameter set: ``fn(dvals, velocity, mass)``.

    The base parameter set is a compile-time constant, so XLA folds the geometry and the fixed
    parameters (faster than passing it as an argument: benchmarks/sweep_constant_base.py); one
    program is compiled per model, base set, tolerance and batch width and kept for the process
    (the four most recently used; the model and the base set are keyed by value).
    """
    import jax

    return jax.jit(jax.vmap(lambda x, y, z: _one_landing(landing.tree, base.tree, x, y, z, rtol=rtol)))


def _simulate_batch(landing, base, dvals, velocity, mass, rtol: float = RTOL):
    """One call of :func:`_batch_program` (tests and benchmarks; ``run_batches`` keeps the program)."""
    return _batch_program(_Constant(landing), _Constant(base), float(rtol))(dvals, velocity, mass)


def envelope_times() -> np.ndarray:
    """The times [s] of the kept force and stroke histories (from ``GAP_M`` above the ground)."""
    return np.linspace(0.0, HORIZON_S, int(HORIZON_S * SAVE_HZ) + 1)[::ENVELOPE_STRIDE]


def landing_of(pset):
    """The landing model of a parameter set: the paper's, plus the catalogue effects it carries.

    The effects come from :func:`lsdjax.catalogue.effects_of` (e.g. an improved model written
    by lsdjax.diagnose), and a term found beyond the catalogue from :func:`lsdjax.catalogue.discovered_of`.
    Sensor dynamics (and a discovered transducer term) and an asymmetric (tilted) landing act on
    recordings and across legs, not on one quarter vehicle's loads, so they are left out.  Returns
    ``(landing, kept, left_out)``: ``landing`` is ``None`` for the paper's model, ``kept`` maps
    the swept effects to their parameters (a discovered term as ``discovered_PLACE``), ``left_out``
    names the others.
    """
    from ..catalogue import CATALOGUE, build_variant, discovered_of, effects_of

    effects = effects_of(pset)
    found = discovered_of(pset)
    if not effects and not found:
        return None, {}, ()
    left_out = tuple(n for n in effects if CATALOGUE[n].where in ("sensors", "initial"))
    left_out += tuple(f"discovered_{d.place}" for d in found if d.place == "transducers")
    terms = [d for d in found if d.place != "transducers"]
    kept = {n: v for n, v in effects.items() if n not in left_out}
    kept.update({f"discovered_{d.place}": {t: float(c) for t, c in zip(d.terms, d.coefficients)} for d in terms})
    catalogue_kept = {n: v for n, v in kept.items() if n in CATALOGUE}
    return ((build_variant(catalogue_kept, discovered=terms).landing if (catalogue_kept or terms) else None), kept, left_out)

