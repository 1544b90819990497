"""Coverage of offset standard errors under drift slower than a free fall (docs/noise.md, Limits).

Eight series of 2500 samples (0.5 s at 5 kHz) of unit white noise plus AR(1) drift, zero offset;
the offset of each is estimated as the series mean (the profiled offset under a white filter)
with its standard error from ``lsdjax.nuisance.nuisance_estimates`` (Gauss-Newton widened by the
long-run inflation of the scores) and, for comparison, the plain Gauss-Newton error.  Prints the
fraction of true offsets within 2 SE over 40 draws, per drift setting.  Numpy only, seconds.

    python benchmarks/drift_coverage.py
"""

import numpy as np

from lsdjax.nuisance import nuisance_estimates

FS, N, SERIES, DRAWS = 5000.0, 2500, 8, 40


def drift(rng, tau_s, rms):
    a = np.exp(-1.0 / (FS * tau_s))
    e = rng.standard_normal(N) * rms * np.sqrt(1 - a * a)
    x = np.empty(N)
    x[0] = rms * rng.standard_normal()
    for t in range(1, N):
        x[t] = a * x[t - 1] + e[t]
    return x


def main():
    rng = np.random.default_rng(1)
    filt = np.zeros((SERIES, 1))
    filt[:, 0] = 1.0
    print("| drift rms / white rms | drift correlation time | plain 2-SE coverage | widened 2-SE coverage |")
    print("|---|---|---|---|")
    for rms, tau in ((0.0, 0.2), (0.4, 0.05), (0.4, 0.2), (1.0, 0.2)):
        plain = widened = 0
        for _ in range(DRAWS):
            y = np.stack([rng.standard_normal(N) + drift(rng, tau, rms) for _ in range(SERIES)])
            est = nuisance_estimates(np.zeros_like(y), y, filt, np.ones(SERIES), offset=True, gain=False)
            se_plain = np.sqrt(max(np.sum((y - y.mean(1, keepdims=True)) ** 2) / (y.size - SERIES), 1.0) / N)
            plain += np.sum(np.abs(est["offset"]) < 2 * se_plain)
            widened += np.sum(np.abs(est["offset"]) < 2 * est["offset_se"])
        total = DRAWS * SERIES
        print(f"| {rms:g} | {tau:g} s | {plain / total:.2f} | {widened / total:.2f} |")


if __name__ == "__main__":
    main()
