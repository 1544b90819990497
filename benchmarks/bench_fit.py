"""Gradient-based fitting against the paper's derivative-free approach, on the same problems.

Run by hand:  python benchmarks/bench_fit.py
Problems (bundled synthetic campaign, damper 1, paper's start vector):
  * quasi-static stage: 7 parameters, loss = RRMS^2 of the quasi-static force;
  * drop stage: Cd, loss = sum over both conditions of RRMS^2 of the local damper force.
Optimisers, all on the same unconstrained coordinates and the same loss:
  * lsdjax Levenberg-Marquardt (forward-mode Jacobian through diffrax);
  * optax Adam (reverse-mode gradient through diffrax), 150 iterations (30 for the drop), learning rate 0.05;
  * scipy Nelder-Mead (as MATLAB's fminsearch, which the paper used), default tolerances, 3000 evaluations at most.
Reported: loss reached (as RRMS), function evaluations (Jacobian/gradient evaluations counted separately), wall time.
"""

import datetime
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

import lsdjax as L
from lsdjax.data import load_dataset
from lsdjax.fit import _problems as P
from lsdjax.fit import _transforms as T
from lsdjax.optimize import adam, levenberg_marquardt

ds = load_dataset("data/synthetic-campaign")
base = L.load_parameter_set("configs/paper.toml").parameters("mean")
rows = []


def problem_qs():
    t = [x for x in ds.quasi_static() if x.damper == 1]
    system = P.qs_motion(t)
    data = jax.tree_util.tree_map(lambda x: x[0], P.qs_data(t, system))
    names = T.QS_NAMES
    d0 = T.start(names)

    def residual(u, mode="forward"):
        return P.qs_residual(base.replace(damper=T.unpack(u, names, d0)), system, data, mode)

    return "quasi-static (7 parameters)", names, np.asarray(T.pack(d0, names)), residual


def problem_drop():
    tests = sorted(ds.drops(), key=lambda x: x.condition)
    data, _ = P.drop_data(tests, [1], L.DamperModel())
    data = jax.tree_util.tree_map(lambda x: x[0], data)
    fitted_qs = {"air_content": 1.06e-3, "liquid_bulk_modulus_Pa": 9.74e8, "bulk_modulus_slope": 12.12, "friction_rate_N_m": 2.95e5,
                 "friction_rate_slope_N_m_Pa": 3.09e-3, "friction_threshold_m": 4.9e-4, "stick_damping_N_s_m": 100.0}
    names = T.DROP_NAMES
    d0 = T.start(names, fitted_qs)

    def residual(u, mode="forward"):
        return P.drop_residual(base.replace(damper=T.unpack(u, names, d0)), data, mode)

    return "drop, Cd (1 parameter)", names, np.asarray(T.pack(d0, names)), residual


for make, adam_steps in ((problem_qs, 150), (problem_drop, 30)):
    label, names, u0, residual = make()
    loss = jax.jit(lambda u: jnp.sum(residual(u) ** 2))
    loss(jnp.asarray(u0)).block_until_ready()  # compile
    # Levenberg-Marquardt (ours); compile first on a throwaway run, then time
    lm_res = lambda a, b: residual(a)
    levenberg_marquardt(lm_res, u0[None], jnp.zeros(1), max_iterations=1)
    t = time.perf_counter()
    r = levenberg_marquardt(lm_res, u0[None], jnp.zeros(1))
    t_lm = time.perf_counter() - t
    rows.append((label, "Levenberg-Marquardt (lsdjax)", np.sqrt(r.cost[0]), f"{2 * r.iterations + 1} residuals + {r.iterations} Jacobians", t_lm))
    # optax Adam
    ad_res = lambda a, b: residual(a, "reverse")
    adam(ad_res, u0[None], jnp.zeros(1), iterations=2)
    t = time.perf_counter()
    ra = adam(ad_res, u0[None], jnp.zeros(1), iterations=adam_steps)
    rows.append((label, f"optax Adam, {adam_steps} steps", np.sqrt(ra.cost[0]), f"{adam_steps} value+gradient", time.perf_counter() - t))
    # Nelder-Mead (fminsearch)
    count = {"n": 0}

    def f(u):
        count["n"] += 1
        return float(loss(jnp.asarray(u)))

    t = time.perf_counter()
    nm = scipy.optimize.minimize(f, u0, method="Nelder-Mead", options={"maxfev": 3000})
    rows.append((label, "scipy Nelder-Mead (fminsearch)", np.sqrt(nm.fun), f"{count['n']} residuals", time.perf_counter() - t))
    print(rows[-3:], flush=True)

print(f"\n### Fitting: gradient-based vs derivative-free — {datetime.date.today()}\n")
print(f"- machine: {platform.platform()}, {os.cpu_count()} CPUs; command: `python benchmarks/bench_fit.py`\n")
print("| problem | optimiser | RRMS reached | evaluations | wall time [s] |")
print("|---|---|---|---|---|")
for label, opt, rr, ev, wt in rows:
    print(f"| {label} | {opt} | {100 * rr:.4f} % | {ev} | {wt:.1f} |")
