"""Make the SYNTHETIC rig export of data/raw-example from data/synthetic-campaign.

    python data/raw-example/make_raw_example.py            # rewrite the CSV files next to this script
    python data/raw-example/make_raw_example.py --out DIR  # write them into DIR instead

The output is deterministic (fixed seed, fixed number formats): running it again
gives the same bytes.  What it makes, and the rig conventions it imitates, are
described in README.md beside it; map.toml imports it back
(``python -m lsdjax.data import data/raw-example --out DIR``).

How a campaign record becomes a "raw" one:

* each channel of the campaign (5 kHz drops, 30 Hz quasi-static) is extended
  before t = 0 with a period of rest (the rest level plus white noise of the
  campaign's own noise level) and made a continuous signal by band-limited
  8x upsampling (a Kaiser-windowed sinc that passes through every sample) and
  a cubic spline;
* at the release (drops) the rest signal is blended into the campaign's over
  +-0.5 ms with a raised cosine, so the body acceleration falls from 0 to -g
  symmetrically about t = 0;
* the signal is sampled at the rig's own times (a slightly jittered 20 kHz
  clock, a uniform 10 kHz and 8 kHz pair of DAQs, a jittered 30 Hz machine
  log) on a clock whose zero is not the release, and written in the rig's units
  and sign conventions (mm, kN, V, g; load cells compression positive; LVDTs
  reading extension from their own zero; an accelerometer that reads +1 g at
  rest).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import oaconvolve

from lsdjax.data import load_dataset, load_truth

HERE = Path(__file__).resolve().parent
CAMPAIGN = HERE.parent / "synthetic-campaign"
SEED = 15
G_M_S2 = 9.80665  # standard gravity: the rig's accelerometer unit "g"
UP = 8  # band-limited upsampling factor of the campaign's records
SINC_HALF, SINC_BETA = 64, 10.0  # the upsampling sinc's half length (input samples) and Kaiser window
BLEND_S = 0.5e-3  # half-width of the raised-cosine blend from rest into the drop at the release

# The rig's conventions (map.toml undoes them).
LVDT_ZERO_MM = {1: 60.12, 2: 59.87, 3: 60.31, 4: 59.95}  # LVDT reading at full extension; it reads extension
AUX_N_PER_V = 2500.0  # auxiliary-strut load cell amplifiers: 2.5 kN per volt, compression positive
CROSSHEAD_ZERO_MM = 104.35  # test-machine crosshead position at the damper's full extension, compression positive

# Drop c1 (0.04 m): one file, 20 kHz with +-10 % clock jitter, trigger column, leg 4's aux channel failed.
C1_FILE = "rig_drop_040mm.csv"
C1_RATE_HZ, C1_JITTER_S = 20000.0, 5e-6
C1_T0_S, C1_PRE_S, C1_POST_S = 0.0400137, 0.040, 0.260
# Drop c2 (0.10 m): two DAQs on one clock, strokes + acceleration at 10 kHz, forces at 8 kHz, no trigger.
C2_FILES = ("daq_a_drop_100mm.csv", "daq_b_drop_100mm.csv")
C2_T0_S, C2_PRE_S, C2_POST_S = 0.0302468, 0.030, 0.280
C2_RATES_HZ, C2_STARTS_S = (10000.0, 8000.0), (0.0, 25e-6)
# Quasi-static test of damper 1: machine log at 30 Hz with +-5 % jitter, cycle starts at machine time 12.5 s.
QS_FILE = "machine_qs_d1.csv"
QS_RATE_HZ, QS_JITTER_S, QS_T0_S, QS_HOLD_S = 30.0, 1.0 / 600.0, 12.5, 1.0


def upsample(seq: np.ndarray) -> np.ndarray:
    """``seq`` upsampled ``UP``-fold by a Kaiser-windowed sinc (beta 10, 64 input samples each
    side): band-limited to the input's Nyquist frequency and passing exactly through every
    input sample (the sinc is 1 at its centre and 0 at the other input samples)."""
    n = np.arange(-SINC_HALF * UP, SINC_HALF * UP + 1)
    h = np.sinc(n / UP) * np.kaiser(n.shape[0], SINC_BETA)
    stuffed = np.zeros(seq.shape[0] * UP)
    stuffed[::UP] = seq
    return oaconvolve(stuffed, h, mode="same")


def continuous(samples: np.ndarray, rate_hz: float, n_before: int, rest: np.ndarray | float) -> CubicSpline:
    """A continuous signal through ``samples`` (taken at ``k / rate_hz``, k >= 0) that holds
    ``rest`` (a level or ``n_before`` samples) for ``n_before`` samples before t = 0:
    band-limited ``UP``-fold upsampling, then a cubic spline of the upsampled record."""
    before = np.broadcast_to(rest, (n_before,)).astype(float)
    fine = upsample(np.concatenate([before, samples]))
    t = (np.arange(fine.shape[0]) - UP * n_before) / (UP * rate_hz)
    return CubicSpline(t, fine)


def blend(t: np.ndarray) -> np.ndarray:
    """Weight of the drop (vs the rest before it): 0 before -BLEND_S, 1 after +BLEND_S, raised cosine between."""
    x = np.clip((t + BLEND_S) / (2 * BLEND_S), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def drop_signals(test, noise: dict, t: np.ndarray, pre_s: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The drop's channels (SI, the format's conventions) at times ``t`` from its release,
    with a rest period before it."""
    rate = test.sample_rate_hz
    n_before = int(np.ceil(pre_s * rate)) + SINC_HALF  # the sinc's reach: its zero-padded edge stays before the first raw sample
    channels = {}
    for name, x in test.columns().items():
        if name == "time_s":
            continue
        sigma = noise["accel_m_s2"] if name == "accel_m_s2" else noise["stroke_m"] if name.startswith("stroke") \
            else noise["force_N"]
        drop = continuous(x, rate, n_before, float(x[0]))
        rest = continuous(sigma * rng.standard_normal(x.shape[0]), rate, n_before,
                          sigma * rng.standard_normal(n_before))
        w = blend(t)
        channels[name] = (1.0 - w) * rest(t) + w * drop(t)
    return channels


def rig_columns(sig: dict[str, np.ndarray], legs_aux: tuple[int, ...]) -> dict[str, tuple[str, np.ndarray]]:
    """The rig's columns (name -> (format, values)) from the format's channels."""
    cols: dict[str, tuple[str, np.ndarray]] = {}
    for k in (1, 2, 3, 4):
        cols[f"LVDT{k} [mm]"] = ("%.4f", LVDT_ZERO_MM[k] - 1e3 * sig[f"stroke_m_{k}"])
    for k in (1, 2, 3, 4):
        cols[f"LC_MAIN{k} [kN]"] = ("%.5f", -1e-3 * sig[f"main_force_N_{k}"])
    for k in legs_aux:
        cols[f"AUX{k} [V]"] = ("%.5f", -sig[f"aux_force_N_{k}"] / AUX_N_PER_V)
    cols["ACC_Z [g]"] = ("%.5f", sig["accel_m_s2"] / G_M_S2 + 1.0)
    return cols


def write_csv(path: Path, columns: dict[str, tuple[str, np.ndarray]], preamble: tuple[str, ...] = ()) -> None:
    """Write ``columns`` (name -> (printf format, values)) as CSV with ``preamble`` lines first."""
    fmt = ",".join(f for f, _ in columns.values())
    rows = np.column_stack([v for _, v in columns.values()])
    lines = [*preamble, ",".join(columns), *(fmt % tuple(r) for r in rows)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="\n")


def make(out: Path) -> list[Path]:
    """Write the raw example's CSV files into ``out``; return their paths."""
    ds = load_dataset(CAMPAIGN)
    noise = load_truth(CAMPAIGN)["noise_rms"]
    rng = np.random.default_rng(SEED)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    # Drop c1: one file at a jittered 20 kHz, with a trigger and a temperature column.
    n = int(round((C1_PRE_S + C1_POST_S) * C1_RATE_HZ))
    tau = np.arange(n) / C1_RATE_HZ + rng.uniform(-C1_JITTER_S, C1_JITTER_S, n)
    tau[0] = 0.0
    sig = drop_signals(ds.get("drop-c1"), noise, tau - C1_T0_S, C1_PRE_S, rng)
    cols = {"Time [ms]": ("%.4f", 1e3 * tau)}
    trig = 5.0 * np.clip((tau - C1_T0_S) / 0.2e-3 + 0.5, 0.0, 1.0) + 0.002 * rng.standard_normal(n)
    cols["TRIG [V]"] = ("%.3f", trig)
    cols.update(rig_columns(sig, legs_aux=(1, 2, 3)))
    cols["Temp [degC]"] = ("%.1f", 21.4 + 0.03 * rng.standard_normal(n))
    write_csv(out / C1_FILE, cols)
    written.append(out / C1_FILE)

    # Drop c2: two DAQs on one clock (strokes + acceleration; forces), no trigger.
    for part, (file, rate, start) in enumerate(zip(C2_FILES, C2_RATES_HZ, C2_STARTS_S)):
        n = int(round((C2_PRE_S + C2_POST_S - start) * rate))
        tau = start + np.arange(n) / rate
        sig = drop_signals(ds.get("drop-c2"), noise, tau - C2_T0_S, C2_PRE_S, rng)
        cols_all = {"Time [ms]": ("%.4f", 1e3 * tau), **rig_columns(sig, legs_aux=(1, 2, 3, 4))}
        keep = (lambda c: c.startswith(("LVDT", "ACC"))) if part == 0 else (lambda c: c.startswith(("LC_", "AUX")))
        write_csv(out / file, {c: v for c, v in cols_all.items() if c == "Time [ms]" or keep(c)})
        written.append(out / file)

    # Quasi-static test of damper 1: a machine log at a jittered 30 Hz, holding before and after the cycle.
    qs = ds.get("qs-d1")
    hold = int(QS_HOLD_S * QS_RATE_HZ)
    n_ext = hold + SINC_HALF
    force_pre = float(qs.force_N[:hold].mean()) + noise["qs_force_N"] * rng.standard_normal(n_ext)
    force_post = float(qs.force_N[-hold:].mean()) + noise["qs_force_N"] * rng.standard_normal(n_ext)
    stroke_post = np.full(n_ext, float(qs.stroke_m[-1]))
    stroke = continuous(np.concatenate([qs.stroke_m, stroke_post]), QS_RATE_HZ, n_ext, 0.0)
    force = continuous(np.concatenate([qs.force_N, force_post]), QS_RATE_HZ, n_ext, force_pre)
    n = int(round((qs.duration_s + 2 * QS_HOLD_S) * QS_RATE_HZ)) + 1
    tau = QS_T0_S - QS_HOLD_S + np.arange(n) / QS_RATE_HZ + rng.uniform(-QS_JITTER_S, QS_JITTER_S, n)
    t = tau - QS_T0_S
    step = np.where(t < 0, 0, np.where(t <= qs.duration_s, 1, 2)).astype(float)
    cols = {"t [s]": ("%.5f", tau), "Crosshead [mm]": ("%.4f", CROSSHEAD_ZERO_MM + 1e3 * stroke(t)),
            "Load [kN]": ("%.5f", -1e-3 * force(t)), "Step": ("%d", step)}
    write_csv(out / QS_FILE, cols, preamble=("# SYNTHETIC machine log (lsdjax data/raw-example): damper 1, "
                                             "constant-speed cycle 0.2 mm/s", "# machine clock in s; Step 0 hold, 1 cycle, 2 hold"))
    written.append(out / QS_FILE)
    return written


def main(argv: list[str] | None = None) -> int:
    """Command line: write the CSV files (into ``--out``, default this folder) and list them."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=HERE, help="folder to write the CSV files into (default: this folder)")
    args = ap.parse_args(argv)
    for path in make(args.out):
        print(f"{path}  {path.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
