"""Coverage of a physical parameter's standard error under drift slower than a free fall (docs/noise.md).

A linear stand-in for a drop's parameter: each of ``SERIES`` records (0.5 s at 5 kHz) carries a
signature ``b * s(t)`` (a rebound-long bump, different in each series, as a parameter moves the
legs and channels differently) plus unit white noise plus AR(1) drift, and a zero offset that is
profiled (each series' mean removed, as :func:`lsdjax.nuisance.profile` does under a white filter).
``b`` is estimated by least squares; its standard error by

* Gauss-Newton, scaled by the reduced chi-square (white-noise theory);
* the Newey-West sandwich the diagnosis used until now (Bartlett kernel, bandwidth a quarter of
  the record: :func:`lsdjax.data.long_run_covariance`);
* the cluster sandwich over whole series (:func:`lsdjax.data.series_covariance`): every lag of a
  series counted, the series independent of one another;
* what the diagnosis reports now, the largest of the three.

Prints the fraction of draws whose estimate lies within 2 SE of the truth, per drift setting, and
the median ratio of each error to the estimates' own scatter.  Numpy only, seconds.

    python benchmarks/parameter_coverage.py [--series 26] [--draws 400]
"""

import argparse

import numpy as np

from lsdjax.data import long_run_covariance, series_covariance

FS, N = 5000.0, 2500


def drift(rng, tau_s, rms, size):
    """``size`` independent stationary AR(1) series of rms ``rms`` and correlation time ``tau_s``."""
    a = np.exp(-1.0 / (FS * tau_s))
    e = rng.standard_normal((size, N)) * rms * np.sqrt(1 - a * a)
    x = np.empty((size, N))
    x[:, 0] = rms * rng.standard_normal(size)
    for t in range(1, N):
        x[:, t] = a * x[:, t - 1] + e[:, t]
    return x


def signatures(rng, series):
    """Each series' response to the parameter: a bump centred 0.2-0.35 s, 40-100 ms wide, of amplitude 0.5-2."""
    t = np.arange(N) / FS
    c = rng.uniform(0.2, 0.35, series)[:, None]
    w = rng.uniform(0.04, 0.1, series)[:, None]
    return rng.uniform(0.5, 2.0, series)[:, None] * np.exp(-0.5 * ((t - c) / w) ** 2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--series", type=int, default=26)
    ap.add_argument("--draws", type=int, default=400)
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    s = signatures(rng, args.series)
    j = s - s.mean(axis=1, keepdims=True)  # the offset profiled out
    a = float(np.sum(j * j))
    print(f"- {args.series} series of {N} samples, {args.draws} draws per row; `python benchmarks/parameter_coverage.py "
          f"--series {args.series} --draws {args.draws}`")
    print("\n| drift rms / white rms | correlation time | 2-SE coverage: Gauss-Newton | Newey-West | series | the largest "
          "| error / scatter: Gauss-Newton | Newey-West | series | the largest |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for rms, tau in ((0.0, 0.2), (0.4, 0.05), (0.4, 0.2), (1.0, 0.2), (1.0, 0.5)):
        err, ses = [], []
        for _ in range(args.draws):
            y = rng.standard_normal((args.series, N)) + (drift(rng, tau, rms, args.series) if rms else 0.0)
            y = y - y.mean(axis=1, keepdims=True)
            b = float(np.sum(j * y)) / a  # the truth is b = 0
            r = y - b * j
            s2 = float(np.sum(r * r)) / (r.size - args.series - 1)
            g = (j * r)[..., None]
            ses.append([np.sqrt(s2 / a), np.sqrt(long_run_covariance(g)[0, 0]) / a, np.sqrt(series_covariance(g)[0, 0]) / a])
            err.append(b)
        err, ses = np.asarray(err), np.asarray(ses)
        ses = np.concatenate([ses, ses.max(axis=1, keepdims=True)], axis=1)
        cover = [np.mean(np.abs(err) < 2 * ses[:, k]) for k in range(4)]
        ratio = [np.median(ses[:, k]) / np.std(err) for k in range(4)]
        print(f"| {rms:g} | {tau:g} s | " + " | ".join(f"{c:.2f}" for c in cover) + " | "
              + " | ".join(f"{q:.2f}" for q in ratio) + " |")


if __name__ == "__main__":
    main()
