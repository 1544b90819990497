"""Learned residual terms and the form of what they learned (an addition; not in the paper).

Beyond the catalogue of candidate physics, the diagnosis fits a small network
inside the vector field (:class:`lsdjax.physics.learned_residual.LearnedForce`)
together with the physical parameters, then states the form of what the network
learned by sparse regression over a library of state functions (SINDy: sequentially
thresholded least squares).  The result is reported as *unexplained structure*, with
the form found.

* :func:`train` - optax Adam (gradient clipping + Adam) on ``loss_fn(model)``, compiled once.
* :func:`library` - candidate terms built from named state arrays.
* :func:`stlsq` - sequentially thresholded least squares.
* :func:`sparse_form` - the sparsest adequate form, the threshold chosen by BIC.

The regression runs in numpy (it is small and outside the ODE).
"""

from __future__ import annotations

from .. import _x64  # noqa: F401  (float64)

import dataclasses
import functools
import itertools
import math
from typing import Callable, Mapping, Optional, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..errors import LsdjaxError


class TrainingError(LsdjaxError, FloatingPointError):
    """Training met a non-finite loss or gradient; ``step``, the best ``model`` so far and ``history`` are attached."""

    def __init__(self, message: str, step: int, model, history: np.ndarray):
        super().__init__(message)
        self.step, self.model, self.history = step, model, history


# ----------------------------------------------------------------------------------------------- training


def _norm(tree) -> jnp.ndarray:
    """Global 2-norm of the array leaves of ``tree``."""
    leaves = [jnp.sum(jnp.square(x)) for x in jax.tree_util.tree_leaves(tree) if eqx.is_inexact_array(x)]
    return jnp.sqrt(sum(leaves)) if leaves else jnp.zeros(())


@functools.lru_cache(maxsize=32)  # one compiled step per (loss, settings): repeated train() calls do not recompile
def _make_step(loss_fn: Callable, learning_rate: float, clip_norm: float):
    optimizer = optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(learning_rate))

    @eqx.filter_jit
    def step(model, opt_state, args):
        call = loss_fn if args is None else (lambda m: loss_fn(m, args))
        loss, grads = eqx.filter_value_and_grad(call)(model)
        updates, opt_state = optimizer.update(grads, opt_state, eqx.filter(model, eqx.is_inexact_array))
        return eqx.apply_updates(model, updates), opt_state, loss, _norm(grads)

    return optimizer, step


def train(loss_fn: Callable, model, *, steps: int = 200, learning_rate: float = 3e-3, clip_norm: float = 1.0,
          progress: Optional[Callable[[int, float], None]] = None, args=None, patience: Optional[int] = None,
          min_gain: float = 0.0):
    """Minimise ``loss_fn(model) -> scalar`` over the inexact-array leaves of ``model`` (any pytree).

    With ``args`` (a pytree: data the loss reads but does not train), ``loss_fn(model, args)``:
    the data are arguments of the compiled step, not constants in it, so training the same loss on
    other data of the same shapes reuses the compiled step.

    ``optax.chain(clip_by_global_norm(clip_norm), adam(learning_rate))``; gradients by
    ``eqx.filter_value_and_grad``.  The step (model and optimiser state as arguments) is
    compiled once by ``eqx.filter_jit`` and cached per ``(loss_fn, learning_rate,
    clip_norm)``.  Leaves that should stay fixed are either non-arrays / integer arrays,
    or pass through ``jax.lax.stop_gradient`` in ``loss_fn`` (as ``LearnedForce``'s scales do).

    With ``patience``, training stops early on a plateau: when the best loss of the last
    ``patience`` evaluations is lower than the best before them by less than ``min_gain`` times
    the first loss (the first loss is the untrained model's, so ``min_gain`` is a fraction of
    what there was to gain).

    Returns ``(best_model, history)``: the model with the lowest loss seen (the final one
    included) and the loss before each update plus the final loss (``steps + 1`` values, fewer
    when stopped on a plateau).  ``progress(step, loss)`` is called after each evaluation.

    Raises :class:`TrainingError` naming the step when the loss or the gradient about to be
    applied is not finite (the best model so far is attached to the error).  The cache keeps
    a reference to up to 32 loss functions (and the data they close over).
    """
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    if patience is not None and patience < 1:
        raise ValueError(f"patience must be >= 1 or None, got {patience}")
    optimizer, step = _make_step(loss_fn, float(learning_rate), float(clip_norm))
    opt_state = optimizer.init(eqx.filter(model, eqx.is_inexact_array))
    best_model, best_loss, history = model, math.inf, []
    for i in range(steps + 1):
        new_model, new_state, loss, gnorm = step(model, opt_state, args)  # the last call only evaluates the final model
        loss, gnorm = float(loss), float(gnorm)
        history.append(loss)
        if progress:
            progress(i, loss)
        if not math.isfinite(loss):
            raise TrainingError(f"train: non-finite loss ({loss}) at step {i} of {steps}", i, best_model, np.asarray(history))
        if loss < best_loss:
            best_model, best_loss = model, loss
        if i < steps and not math.isfinite(gnorm):  # the final call's gradient is not used
            raise TrainingError(f"train: non-finite gradient at step {i} of {steps} (loss {loss:.6g})", i, best_model, np.asarray(history))
        if patience is not None and i >= patience and i < steps:
            before = min(history[:-patience])
            if before - best_loss < min_gain * abs(history[0]):
                break  # the last ``patience`` steps gained less than ``min_gain`` of the first loss
        model, opt_state = new_model, new_state
    return best_model, np.asarray(history)


# ------------------------------------------------------------------------------------------ sparse regression


def library(features: Mapping[str, np.ndarray], degree: int = 2) -> dict[str, np.ndarray]:
    """Candidate terms from named state arrays, in the features' own units (NOT normalised;
    :func:`stlsq` normalises the columns itself, so coefficients come out in physical units).

    For features ``x, y, ...`` (arrays of one shape, flattened): the constant ``"1"``; the
    monomials of total degree 1 to ``degree`` (``"x"``, ``"x^2"``, ``"x*y"``, ``"x^3"``,
    ``"x^2*y"``, ...); and for each feature the smooth odd terms ``"x*|x|"`` (quadratic,
    e.g. turbulent-loss or drag form) and ``"x^3"`` (added when ``degree < 3``).  No sign
    functions, so every term is smooth enough to be told apart from a network's output.
    """
    if degree < 1:
        raise ValueError(f"degree must be >= 1, got {degree}")
    names = list(features)
    if not names:
        raise ValueError("library needs at least one feature")
    cols = [np.asarray(features[k], dtype=np.float64).reshape(-1) for k in names]
    n = cols[0].shape[0]
    if any(c.shape[0] != n for c in cols):
        raise ValueError(f"features must all have the same size; got {[c.shape[0] for c in cols]}")
    out = {"1": np.ones(n)}
    for d in range(1, degree + 1):
        for combo in itertools.combinations_with_replacement(range(len(names)), d):
            counts = {i: combo.count(i) for i in sorted(set(combo))}
            name = "*".join(names[i] if c == 1 else f"{names[i]}^{c}" for i, c in counts.items())
            out[name] = np.prod([cols[i] ** c for i, c in counts.items()], axis=0)
    for name, x in zip(names, cols):
        out[f"{name}*|{name}|"] = x * np.abs(x)
        out.setdefault(f"{name}^3", x ** 3)
    return out


def stlsq(theta: np.ndarray, target: np.ndarray, threshold: float, ridge: float = 1e-6, max_iter: int = 20) -> np.ndarray:
    """Sequentially thresholded least squares (SINDy; Brunton, Proctor & Kutz 2016).

    ``theta``: ``(n, k)`` library, ``target``: ``(n,)``.  The columns are normalised to unit
    RMS and the target to unit RMS, and the threshold is ABSOLUTE on these normalised
    coefficients: a term is dropped when ``|xi_j| * rms(theta_j) < threshold * rms(target)``,
    i.e. when its typical contribution is below ``threshold`` times the target's typical
    size.  Each pass solves the ridge-regularised normal equations
    ``(A^T A / n + ridge I) xi = A^T y / n`` on the surviving columns (``ridge`` is relative,
    as the normalised ``A^T A / n`` has a unit diagonal); it stops when the surviving set no
    longer changes or after ``max_iter`` passes.  All-zero columns get a zero coefficient.

    Returns the ``(k,)`` coefficients in the ORIGINAL units of ``theta`` and ``target``.
    """
    theta = np.asarray(theta, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64).reshape(-1)
    if theta.ndim != 2 or theta.shape[0] != y.shape[0]:
        raise ValueError(f"theta must be (n, k) with n = len(target) = {y.shape[0]}; got {theta.shape}")
    n, k = theta.shape
    col = np.sqrt(np.mean(theta ** 2, axis=0))
    ys = float(np.sqrt(np.mean(y ** 2)))
    if ys == 0.0:
        return np.zeros(k)
    usable = col > 0
    a = np.where(usable, theta / np.where(usable, col, 1.0), 0.0)
    b = y / ys

    def fit(active):
        xi = np.zeros(k)
        if active.any():
            aa = a[:, active]
            xi[active] = np.linalg.solve(aa.T @ aa / n + ridge * np.eye(aa.shape[1]), aa.T @ b / n)
        return xi

    active = usable.copy()
    for _ in range(max(int(max_iter), 1)):
        keep = active & (np.abs(fit(active)) >= threshold)
        if np.array_equal(keep, active):
            break
        active = keep
    xi = fit(active)
    return np.where(usable, xi * ys / np.where(usable, col, 1.0), 0.0)


# ------------------------------------------------------------------------------------------------ the form

_BASES = ("N", "Pa", "W", "J", "kg", "m", "s", "rad")
# unit suffixes of lsdjax's context keys (``stroke_m``, ``velocity_m_s``, ``p1_Pa``, ``flow_m3_s``, ...)
_SUFFIX_UNITS = {
    "m": {"m": 1}, "m_s": {"m": 1, "s": -1}, "m_s2": {"m": 1, "s": -2}, "m3": {"m": 3}, "m3_s": {"m": 3, "s": -1},
    "Pa": {"Pa": 1}, "N": {"N": 1}, "W": {"W": 1}, "kg": {"kg": 1}, "rad": {"rad": 1}, "s": {"s": 1},
}


def _units_of_feature(name: str) -> Optional[dict]:
    best = None
    for suffix, unit in _SUFFIX_UNITS.items():
        if name.endswith("_" + suffix) and (best is None or len(suffix) > len(best[0])):
            best = (suffix, unit)
    return dict(best[1]) if best else None


def _parse_units(text: Optional[str]) -> Optional[dict]:
    """``"N"``, ``"Pa"``, ``"m/s"``, ``"N s/m"`` -> exponents (a small parser for the target's units)."""
    if text is None:
        return None
    num, _, den = text.partition("/")
    out: dict = {}
    for part, sign in ((num, 1), (den, -1)):
        for tok in part.split():
            base, _, exp = tok.partition("^")
            out[base] = out.get(base, 0) + sign * (int(exp) if exp else 1)
    return out


def _term_units(term: str, units: Mapping[str, Optional[dict]]) -> Optional[dict]:
    if term == "1":
        return {}
    out: dict = {}
    for factor in term.split("*"):
        name = factor.strip("|")
        name, _, exp = name.partition("^")
        u = units.get(name)
        if u is None:
            return None
        for base, e in u.items():
            out[base] = out.get(base, 0) + e * (int(exp) if exp else 1)
    return out


def _format_units(u: dict) -> str:
    order = sorted(u, key=lambda b: (_BASES.index(b) if b in _BASES else len(_BASES), b))
    fmt = lambda b, e: b if e == 1 else f"{b}^{e}"  # noqa: E731
    num = " ".join(fmt(b, u[b]) for b in order if u[b] > 0)
    den = " ".join(fmt(b, -u[b]) for b in order if u[b] < 0)
    if not den:
        return num
    return f"{num or '1'}/" + (f"({den})" if " " in den else den)


def _coef_units(term: str, target_units: Optional[dict], feature_units: Mapping[str, Optional[dict]]) -> str:
    tu = _term_units(term, feature_units)
    if target_units is None or tu is None:
        return "[target per term]"
    out = dict(target_units)
    for base, e in tu.items():
        out[base] = out.get(base, 0) - e
    return _format_units({b: e for b, e in out.items() if e != 0})


@dataclasses.dataclass(frozen=True)
class SparseForm:
    """The form found: the surviving library terms, their coefficients (physical units), the
    fit's ``r2`` (coefficient of determination against the target), and a readable formula."""

    terms: list[str]
    coefficients: list[float]
    r2: float
    n_terms: int
    text: str
    threshold: float = float("nan")  # the threshold BIC chose (normalised, see stlsq)
    bic: float = float("nan")
    n_effective: float = float("nan")  # the sample count BIC assumed

    def to_dict(self) -> dict:
        """Plain python types (JSON-ready)."""
        return {"terms": list(self.terms), "coefficients": [float(c) for c in self.coefficients], "r2": float(self.r2),
                "n_terms": int(self.n_terms), "text": str(self.text), "threshold": float(self.threshold), "bic": float(self.bic),
                "n_effective": float(self.n_effective)}

    def dominant(self) -> Optional[str]:
        """The term with the largest typical contribution (:func:`sparse_form` sorts
        :attr:`terms` by ``|coefficient| * rms(term)``); None for the empty form."""
        return self.terms[0] if self.terms else None


def effective_samples(residual: np.ndarray, floor: float = 0.0) -> float:
    """AR(1) effective sample size ``n (1 - rho) / (1 + rho)`` of a residual series, clipped to
    ``[2, n]``; ``rho`` is its lag-1 autocorrelation.  ``n`` when ``sum(residual^2) <= floor``."""
    r = np.asarray(residual, dtype=np.float64).reshape(-1)
    n = r.shape[0]
    ss = float(np.sum(r * r))
    if n < 3 or ss <= floor:
        return float(n)
    rho = float(np.sum(r[1:] * r[:-1]) / ss)
    return float(np.clip(n * (1.0 - rho) / (1.0 + rho), 2.0, n)) if rho < 1.0 else 2.0


def _r2(rss: float, y: np.ndarray) -> float:
    tss = float(np.sum((y - y.mean()) ** 2))
    return 1.0 - rss / tss if tss > 0 else (1.0 if rss == 0 else 0.0)


def sparse_form(features: Mapping[str, np.ndarray], target: np.ndarray, *, degree: int = 2,
                thresholds: Sequence[float] = tuple(np.geomspace(1e-3, 1.0, 31)), ridge: float = 1e-6,
                n_effective: "str | float | None" = "auto", target_name: str = "F", target_units: Optional[str] = None,
                feature_units: Optional[Mapping[str, str]] = None) -> SparseForm:
    """The sparse form of ``target`` (e.g. a learned force evaluated along trajectories) over
    :func:`library` ``(features, degree)``.

    Runs :func:`stlsq` for each threshold (normalised, see there) and picks the support with
    the lowest Bayesian information criterion ``BIC = n_eff ln(RSS) + n_terms ln(n_eff)`` (ties:
    fewer terms); the empty model is a candidate.  Points densely sampled along a trajectory
    are correlated, and a smooth network's approximation error is not independent noise:
    with ``n_eff`` the number of samples, BIC would keep small terms that only fit that error.
    ``n_effective="auto"`` (default) therefore takes the AR(1) effective sample size of the
    residual of the least-squares fit on the whole library, ``n (1 - rho) / (1 + rho)`` with
    ``rho`` its lag-1 autocorrelation IN THE ORDER GIVEN (pass samples in time order;
    clipped to ``[2, n]``; ``n`` when that residual is zero); a number sets ``n_eff``;
    ``None`` uses ``n``.

    The text reads e.g. ``"F = 212 N s/m * velocity_m_s + 35.1 N s^2/m^2 * velocity_m_s*|velocity_m_s|"``:
    terms sorted by their typical contribution (``|coef| * rms(term)``), coefficients to three
    significant figures.  Coefficient units are target units over term units, with feature
    units inferred from lsdjax's name suffixes (``_m``, ``_m_s``, ``_Pa``, ``_m3_s``, ...) or
    given in ``feature_units`` (``{"x": "m"}``); where unknown, "[target per term]".
    """
    y = np.asarray(target, dtype=np.float64).reshape(-1)
    lib = library(features, degree)
    names = list(lib)
    theta = np.stack([lib[k] for k in names], axis=1)
    if theta.shape[0] != y.shape[0]:
        raise ValueError(f"target has {y.shape[0]} values, features {theta.shape[0]}")
    finite = np.isfinite(y) & np.all(np.isfinite(theta), axis=1)
    if not finite.all():
        raise ValueError(f"sparse_form: {int((~finite).sum())} non-finite sample(s) in features or target")
    n = y.shape[0]
    floor = np.finfo(np.float64).eps * max(float(np.sum(y * y)), 1e-300)
    if isinstance(n_effective, str):
        if n_effective != "auto":
            raise ValueError(f"n_effective must be 'auto', None or a number, not {n_effective!r}")
        n_ic = effective_samples(theta @ stlsq(theta, y, 0.0, ridge=ridge) - y, floor)
    else:
        n_ic = float(n if n_effective is None else n_effective)
    if not n_ic > 1.0:
        raise ValueError(f"n_effective must exceed 1, got {n_ic}")

    def bic_of(coefs):
        rss = float(np.sum((theta @ coefs - y) ** 2))
        k = int(np.count_nonzero(coefs))
        return n_ic * math.log(max(rss, floor)) + k * math.log(n_ic), rss, k

    candidates = [(np.zeros(len(names)), math.inf)]
    for thr in sorted(set(float(t) for t in thresholds)):
        candidates.append((stlsq(theta, y, thr, ridge=ridge), thr))
    best = None
    for coefs, thr in candidates:
        bic, rss, k = bic_of(coefs)
        if best is None or bic < best[0] - 1e-9 or (abs(bic - best[0]) <= 1e-9 and k < best[2]):
            best = (bic, rss, k, coefs, thr)
    bic, rss, k, coefs, thr = best
    rms = np.sqrt(np.mean(theta ** 2, axis=0))
    order = [j for j in np.argsort(-np.abs(coefs) * rms) if coefs[j] != 0.0]
    terms = [names[j] for j in order]
    values = [float(coefs[j]) for j in order]
    fu = {k_: _units_of_feature(k_) for k_ in features}
    if feature_units:
        fu.update({k_: _parse_units(v) for k_, v in feature_units.items()})
    tu = _parse_units(target_units)
    parts = []
    for term, c in zip(terms, values):
        u = _coef_units(term, tu, fu)
        body = f"{abs(c):.3g}" + (f" {u}" if u else "") + ("" if term == "1" else f" * {term}")
        parts.append((c < 0, body))
    if parts:
        text = ("-" if parts[0][0] else "") + parts[0][1] + "".join((" - " if neg else " + ") + b for neg, b in parts[1:])
    else:
        text = "0"
    text = f"{target_name} = {text}"
    return SparseForm(terms, values, _r2(rss, y), k, text, thr, bic, n_ic)
