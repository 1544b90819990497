"""Fluid properties, eqs (16)-(25): limits, air dominance and the bulk-modulus identity."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax  # noqa: F401  (enables float64)
from lsdjax.physics import fluid

KW = dict(liquid_bulk_modulus_Pa=9.82e8, bulk_modulus_slope=11.83, polytropic_exponent=1.1, liquid_density_kg_m3=960.0,
          air_density_kg_m3=1.2, liquid_viscosity_Pa_s=9.6e-3, viscosity_air_coefficient=1.5, atmospheric_pressure_Pa=101325.0)


def state(p, xa):
    return fluid.fluid_state(jnp.asarray(p), air_content=xa, **KW)


@pytest.mark.parametrize("p", [1e5, 1e6, 1e7, 4e7])
def test_zero_air_is_pure_liquid(p):
    s = state(p, 0.0)
    b_liq = fluid.liquid_bulk_modulus(p, 9.82e8, 11.83, 101325.0)
    assert float(s.bulk_modulus_Pa) == pytest.approx(float(b_liq), rel=1e-12)
    rho_liq = 960.0 * (b_liq / 9.82e8) ** (1 / 11.83)
    assert float(s.density_kg_m3) == pytest.approx(float(rho_liq), rel=1e-12)
    assert float(s.viscosity_Pa_s) == pytest.approx(9.6e-3, rel=1e-12)


def test_at_atmospheric_pressure_density_is_the_mixture():
    xa = 1.06e-3
    s = state(101325.0, xa)
    assert float(s.density_kg_m3) == pytest.approx(960.0 * (1 - xa) + 1.2 * xa, rel=1e-12)


def test_air_dominates_at_low_pressure_and_vanishes_at_high():
    xa = 1.06e-3
    low, high = state(1.0e5, xa), state(3.0e7, xa)
    b_liq_low = fluid.liquid_bulk_modulus(1.0e5, 9.82e8, 11.83, 101325.0)
    # at Patm the 0.1 % of air makes the mixture ~10x softer than the liquid
    assert float(low.bulk_modulus_Pa) < 0.15 * float(b_liq_low)
    b_liq_high = fluid.liquid_bulk_modulus(3.0e7, 9.82e8, 11.83, 101325.0)
    assert float(high.bulk_modulus_Pa) == pytest.approx(float(b_liq_high), rel=0.02)


@pytest.mark.parametrize("xa", [0.0, 1.06e-3, 0.02])
@pytest.mark.parametrize("p", [2e4, 1e5, 1e6, 1e7, 4e7])
def test_bulk_modulus_is_rho_dp_drho(p, xa):
    """eq (24) against autodiff of eq (23): B = rho / (d rho / dP)."""
    rho = lambda q: state(q, xa).density_kg_m3
    drho = jax.grad(rho)(jnp.asarray(p))
    assert float(rho(p) / drho) == pytest.approx(float(state(p, xa).bulk_modulus_Pa), rel=1e-10)


def test_liquid_bulk_modulus_grows_linearly():
    b = [float(fluid.liquid_bulk_modulus(p, 9.82e8, 11.83, 101325.0)) for p in (101325.0, 101325.0 + 1e7)]
    assert b[1] - b[0] == pytest.approx(11.83 * 1e7, rel=1e-12)


def test_viscosity_rises_with_air():
    assert float(state(1e5, 0.02).viscosity_Pa_s) > float(state(1e5, 0.0).viscosity_Pa_s)
    np.testing.assert_allclose(float(state(1e5, 0.02).viscosity_Pa_s), 9.6e-3 * (1 + 1.5 * 0.02), rtol=1e-3)
