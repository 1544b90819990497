"""Evidence for the reconstructed orifice area and for the reading of the aux strut force.

Run by hand:  python benchmarks/orifice_area_evidence.py
Table 1 prints the orifice area as "2x? mm2" (a Greek letter lost). This script simulates
the paper's 3-DOF drops with the mean damper (Table 4) for a range of total orifice areas,
including the literal 2*pi mm^2, and prints the numbers the paper reports for its own
3-DOF model (section 5, Fig 11) and the measured rebound (Fig 9). It then varies the
ground friction coefficient to see whether the paper's aux strut peaks can be reached.
"""

import math

import numpy as np

import lsdjax as L
from lsdjax.simulation import Simulation, headline_numbers

pset = L.load_parameter_set("configs/paper.toml")
base = pset.parameters("mean")


def run(p):
    out = {}
    for cond, h in ((1, 0.04), (2, 0.10)):
        out[cond] = headline_numbers(Simulation(p).drop(h))
    return out


print("## Orifice area (mean damper, Cd 0.661)\n")
print("| A_o [mm^2] | c1 valley [N] | c1 F(0.097 s) [N] | c1 peak [N] @ t [s] | c2 peak [N] @ t [s] | c1 rebound [mm] | c2 rebound [mm] | c1/c2 max-stroke time [s] |")
print("|---|---|---|---|---|---|---|---|")
print("| paper | -2059.4 | -1035.7 | -3263.2 @ 0.216 | -3941.1 (plateau 0.194-0.253) | 8.79 (measured) | 14.37 (measured) | 0.215 / 0.268 (measured) |")
for area_mm2 in (2 * math.pi, 9.0, 12.0, 15.0, 18.0, 21.0, 24.0):
    c = base.constants
    p = base.replace(constants=L.DamperConstants(**{**{k: getattr(c, k) for k in c.__dataclass_fields__}, "orifice_area_m2": area_mm2 * 1e-6}))
    r = run(p)
    a, b = r[1], r[2]
    print(f"| {area_mm2:.2f} | {a['main_force_touchdown_valley_N']:.0f} | {a['main_force_at_0.097s_N']:.0f} | "
          f"{a['main_force_peak_N']:.0f} @ {a['main_force_peak_time_s']:.3f} | {b['main_force_peak_N']:.0f} @ {b['main_force_peak_time_s']:.3f} | "
          f"{1e3 * a['rebound_m']:.2f} | {1e3 * b['rebound_m']:.2f} | {a['max_stroke_time_s']:.3f} / {b['max_stroke_time_s']:.3f} |")

print("\n## Aux strut peak force vs ground friction coefficient (A_o = 18 mm^2)\n")
print("| mu_c | c1 aux peak [N] | c2 aux peak [N] | c1 aux peak / 2 | c2 aux peak / 2 | c1 main peak [N] |")
print("|---|---|---|---|---|---|")
print("| paper | 1403.5 | 1681.7 | | | -3263.2 |")
for mu in (0.2, 0.5, 1.0):
    v = base.vehicle
    p = base.replace(vehicle=L.VehicleParams(**{**{k: getattr(v, k) for k in v.__dataclass_fields__}, "ground_friction_coefficient": mu}))
    r = run(p)
    print(f"| {mu} | {r[1]['aux_force_peak_N']:.0f} | {r[2]['aux_force_peak_N']:.0f} | {r[1]['aux_force_peak_N'] / 2:.0f} | {r[2]['aux_force_peak_N'] / 2:.0f} | {r[1]['main_force_peak_N']:.0f} |")
