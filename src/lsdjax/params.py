"""Typed parameter pytrees with units in their names; TOML in and out.

Parameter *sets* live apart from models (as in PyBaMM): the configs in
``configs/`` hold the paper's Tables 1-4, and any ``params.toml`` written by
``lsdjax.fit`` (format ``lsd-params/1`` of ``shared/DATA_FORMAT.md``) can be
read in their place.  The eight identified damper parameters use exactly the
names of that format; everything else lives in tool tables
(``[lsdjax.damper_constants]``, ``[lsdjax.vehicle]``, ``[lsdjax.smoothing]``)
which other readers keep and ignore.

Values are validated on the way in (:func:`validate`): a value outside its
physical range raises :class:`ParameterError` naming the table and key.
"""

from __future__ import annotations

from . import _x64  # noqa: F401  (float64)

import dataclasses
import math
import os
import tomllib
from pathlib import Path
from typing import Any, Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .errors import ParameterError

PARAMS_FORMAT = "lsd-params/1"


def _f(x) -> jnp.ndarray:
    return jnp.asarray(x, dtype=jnp.float64)


class DamperParams(eqx.Module):
    """The eight identified parameters of one damper (Table 4; DATA_FORMAT names)."""

    air_content: jnp.ndarray = eqx.field(converter=_f, default=1.06e-3)
    liquid_bulk_modulus_Pa: jnp.ndarray = eqx.field(converter=_f, default=9.82e8)
    bulk_modulus_slope: jnp.ndarray = eqx.field(converter=_f, default=11.83)
    friction_rate_N_m: jnp.ndarray = eqx.field(converter=_f, default=4.37e5)
    friction_rate_slope_N_m_Pa: jnp.ndarray = eqx.field(converter=_f, default=4.21e-3)
    friction_threshold_m: jnp.ndarray = eqx.field(converter=_f, default=4.12e-4)
    stick_damping_N_s_m: jnp.ndarray = eqx.field(converter=_f, default=133.76)
    discharge_coefficient: jnp.ndarray = eqx.field(converter=_f, default=0.661)


class DamperConstants(eqx.Module):
    """Fixed damper and fluid constants (Table 1, Table 3 friction, and additions)."""

    liquid_density_kg_m3: jnp.ndarray = eqx.field(converter=_f, default=960.0)
    liquid_viscosity_Pa_s: jnp.ndarray = eqx.field(converter=_f, default=9.6e-3)
    vapor_molar_mass_kg_mol: jnp.ndarray = eqx.field(converter=_f, default=0.162)
    gas_constant_J_mol_K: jnp.ndarray = eqx.field(converter=_f, default=8.3144)
    air_density_kg_m3: jnp.ndarray = eqx.field(converter=_f, default=1.2)
    cylinder_diameter_m: jnp.ndarray = eqx.field(converter=_f, default=0.050)
    rod_diameter_m: jnp.ndarray = eqx.field(converter=_f, default=0.015)
    cylinder_length_m: jnp.ndarray = eqx.field(converter=_f, default=0.096)
    lower_chamber_volume_m3: jnp.ndarray = eqx.field(converter=_f, default=1.77e-4)
    upper_chamber_volume_m3: jnp.ndarray = eqx.field(converter=_f, default=1.79e-6)
    orifice_length_m: jnp.ndarray = eqx.field(converter=_f, default=6.0e-3)
    orifice_area_m2: jnp.ndarray = eqx.field(converter=_f, default=18.0e-6)
    orifice_count: jnp.ndarray = eqx.field(converter=_f, default=2.0)
    contraction_coefficient: jnp.ndarray = eqx.field(converter=_f, default=0.8)
    polytropic_exponent_dynamic: jnp.ndarray = eqx.field(converter=_f, default=1.1)
    polytropic_exponent_quasi_static: jnp.ndarray = eqx.field(converter=_f, default=1.0)
    vapor_pressure_Pa: jnp.ndarray = eqx.field(converter=_f, default=5.0e3)
    temperature_K: jnp.ndarray = eqx.field(converter=_f, default=298.15)
    atmospheric_pressure_Pa: jnp.ndarray = eqx.field(converter=_f, default=101325.0)
    viscosity_air_coefficient: jnp.ndarray = eqx.field(converter=_f, default=1.5)
    friction_stick_increase: jnp.ndarray = eqx.field(converter=_f, default=0.25)
    stribeck_velocity_m_s: jnp.ndarray = eqx.field(converter=_f, default=1.0e-3)
    end_stop_stiffness_N_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e8)
    end_stop_damping_N_s_m: jnp.ndarray = eqx.field(converter=_f, default=2.0e4)


class VehicleParams(eqx.Module):
    """3-DOF vehicle, auxiliary strut and ground contact (Tables 2-3, and additions)."""

    upper_mass_kg: jnp.ndarray = eqx.field(converter=_f, default=44.5)
    lower_mass_kg: jnp.ndarray = eqx.field(converter=_f, default=4.2)
    main_attach_depth_m: jnp.ndarray = eqx.field(converter=_f, default=1.103)  # h_u
    main_attach_offset_m: jnp.ndarray = eqx.field(converter=_f, default=0.445)  # l_u
    aux_attach_depth_m: jnp.ndarray = eqx.field(converter=_f, default=1.513)  # h_d
    aux_attach_offset_m: jnp.ndarray = eqx.field(converter=_f, default=0.463)  # l_d
    main_strut_length_m: jnp.ndarray = eqx.field(converter=_f, default=1.426)  # l_p0
    aux_strut_length_m: jnp.ndarray = eqx.field(converter=_f, default=1.145)  # l_a0
    aux_effective_area_m2: jnp.ndarray = eqx.field(converter=_f, default=5.91e-4)
    aux_elastic_modulus_Pa: jnp.ndarray = eqx.field(converter=_f, default=206e9)
    aux_damping_ratio: jnp.ndarray = eqx.field(converter=_f, default=0.2)
    aux_force_exponent: jnp.ndarray = eqx.field(converter=_f, default=2.0)
    ground_stiffness_N_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e8)
    ground_max_damping_N_s_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e4)
    ground_ramp_depth_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e-4)
    ground_exponent: jnp.ndarray = eqx.field(converter=_f, default=1.5)
    ground_friction_coefficient: jnp.ndarray = eqx.field(converter=_f, default=0.2)
    ground_friction_threshold_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e-4)
    ground_stick_damping_N_s_m: jnp.ndarray = eqx.field(converter=_f, default=2.0e3)
    gravity_m_s2: jnp.ndarray = eqx.field(converter=_f, default=9.81)
    main_rake_angle_deg: jnp.ndarray = eqx.field(converter=_f, default=46.6)  # Table 2, a check only
    aux_rake_angle_deg: jnp.ndarray = eqx.field(converter=_f, default=33.0)  # Table 2, a check only


class Smoothing(eqx.Module):
    """Widths of the smooth switches (addition; the sharp model is the limit -> 0)."""

    cavitation_pressure_width_Pa: jnp.ndarray = eqx.field(converter=_f, default=100.0)
    cavitation_volume_scale_m3: jnp.ndarray = eqx.field(converter=_f, default=1.0e-12)
    friction_displacement_width_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e-7)
    friction_velocity_width_m_s: jnp.ndarray = eqx.field(converter=_f, default=1.0e-6)
    flow_width_m3_s: jnp.ndarray = eqx.field(converter=_f, default=1.0e-9)
    contact_width_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e-6)
    contact_force_width_N: jnp.ndarray = eqx.field(converter=_f, default=1.0)
    strut_width_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e-6)
    end_stop_width_m: jnp.ndarray = eqx.field(converter=_f, default=1.0e-5)
    minimum_pressure_Pa: jnp.ndarray = eqx.field(converter=_f, default=100.0)


class Parameters(eqx.Module):
    """Everything one simulation needs: one damper's identified set plus the fixed sets."""

    damper: DamperParams = DamperParams()
    constants: DamperConstants = DamperConstants()
    vehicle: VehicleParams = VehicleParams()
    smoothing: Smoothing = Smoothing()

    def replace(self, **kw) -> "Parameters":
        """A copy with the named sub-sets (or identified damper keys) replaced."""
        out = self
        for key, value in kw.items():
            if key in ("damper", "constants", "vehicle", "smoothing"):
                out = eqx.tree_at(lambda p, k=key: getattr(p, k), out, value)
            elif key in IDENTIFIED:
                out = eqx.tree_at(lambda p, k=key: getattr(p.damper, k), out, _f(value))
            else:
                raise ParameterError(f"unknown parameter {key!r}")
        return out


IDENTIFIED: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(DamperParams))

# Physical ranges (inclusive lower, exclusive upper where noted); the reason is shown in errors.
RANGES: dict[str, tuple[float, float, str]] = {
    "air_content": (0.0, 0.5, "entrapped-air volume fraction at Patm (a fraction, not percent)"),
    "liquid_bulk_modulus_Pa": (1.0e7, 1.0e11, "liquid bulk modulus at Patm"),
    "bulk_modulus_slope": (0.1, 100.0, "dB/dP, dimensionless"),
    "friction_rate_N_m": (0.0, 1.0e10, "seal friction spring rate K_r0"),
    "friction_rate_slope_N_m_Pa": (-1.0, 1.0, "change of K_r with chamber pressure C_K"),
    "friction_threshold_m": (1.0e-8, 1.0e-1, "stick/slip threshold s_r0"),
    "stick_damping_N_s_m": (0.0, 1.0e7, "stick-mode damping C_r"),
    "discharge_coefficient": (0.05, 1.0, "orifice discharge coefficient C_d"),
    "orifice_area_m2": (1.0e-8, 1.0e-3, "total orifice area A_o"),
    "orifice_count": (1.0, 100.0, "number of identical parallel orifices sharing A_o"),
    "polytropic_exponent_dynamic": (1.0, 1.67, "polytropic exponent of the air"),
    "polytropic_exponent_quasi_static": (1.0, 1.67, "polytropic exponent of the air"),
    "upper_mass_kg": (1.0e-3, 1.0e6, "upper mass"),
    "lower_mass_kg": (1.0e-3, 1.0e6, "lower mass"),
    "ground_friction_coefficient": (0.0, 5.0, "footpad-ground friction coefficient"),
    "aux_force_exponent": (1.0, 5.0, "exponent of the aux strut spring"),
    "ground_exponent": (1.0, 3.0, "exponent of the ground spring"),
}


def _check_value(where: str, key: str, value) -> None:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{where}.{key} = {value!r} is not a finite number")
    lo, hi, what = RANGES.get(key, (0.0, math.inf, "must be positive"))
    if key in RANGES:
        bad = np.any((arr < lo) | (arr >= hi))
        if bad:
            raise ParameterError(f"{where}.{key} = {value!r} is outside its physical range [{lo:g}, {hi:g}) ({what})")
    elif np.any(arr <= 0):
        if not (np.all(arr >= 0) and key.endswith(("damping_N_s_m", "_ratio", "coefficient"))):
            raise ParameterError(f"{where}.{key} = {value!r} must be positive")


def validate(params: "Parameters | DamperParams", where: str = "parameters") -> None:
    """Refuse non-finite or unphysical values, naming the table and key (not traceable)."""
    if isinstance(params, DamperParams):
        for key in IDENTIFIED:
            _check_value(where, key, getattr(params, key))
        return
    for table in ("damper", "constants", "vehicle", "smoothing"):
        sub = getattr(params, table)
        for f in dataclasses.fields(sub):
            _check_value(f"{where}.{table}", f.name, getattr(sub, f.name))
    c, v = params.constants, params.vehicle
    d_cyl, d_rod = float(c.cylinder_diameter_m), float(c.rod_diameter_m)
    if not d_rod < d_cyl:
        raise ParameterError(f"{where}.constants.rod_diameter_m = {d_rod} must be below cylinder_diameter_m = {d_cyl}")
    reach = float(v.main_strut_length_m + v.aux_strut_length_m)
    dist = math.hypot(float(v.main_attach_offset_m - v.aux_attach_offset_m), float(v.main_attach_depth_m - v.aux_attach_depth_m))
    if not (abs(float(v.main_strut_length_m - v.aux_strut_length_m)) < dist < reach):
        raise ParameterError(f"{where}.vehicle: main and auxiliary struts of these lengths cannot meet at a footpad")


# ----------------------------------------------------------------------------- TOML


@dataclasses.dataclass(frozen=True)
class ParameterSet:
    """A parameter file: identified sets per damper, the mean set, and the fixed sets.

    ``extra`` keeps every table and key this tool does not interpret, so a file
    read and written again loses nothing.
    """

    dampers: dict[int, DamperParams]
    mean: DamperParams
    std_error: dict[int, dict[str, float]]
    constants: DamperConstants
    vehicle: VehicleParams
    smoothing: Smoothing
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    source: str = ""

    def parameters(self, damper: "int | str" = "mean") -> Parameters:
        """The :class:`Parameters` of one damper (``"mean"`` for the mean set)."""
        if damper == "mean":
            d = self.mean
        else:
            n = int(damper)
            if n not in self.dampers:
                raise ParameterError(f"{self.source}: no [damper.{n}] table (have {sorted(self.dampers)})")
            d = self.dampers[n]
        return Parameters(d, self.constants, self.vehicle, self.smoothing)


def _table_to_module(cls, table: Mapping[str, Any], where: str):
    known = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in table.items():
        if key in known:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"{where}.{key} = {value!r} is not a number")
            _check_value(where, key, value)
            kwargs[key] = float(value)
    return cls(**kwargs)


def _identified(table: Mapping[str, Any], where: str, required: bool) -> DamperParams:
    if required:
        missing = [k for k in IDENTIFIED if k not in table]
        if missing:
            raise ParameterError(f"{where} lacks required key(s): {', '.join(missing)}")
    return _table_to_module(DamperParams, table, where)


def load_parameter_set(path: "str | os.PathLike") -> ParameterSet:
    """Read a parameter file (``format = "lsd-params/1"``), validating every value."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"{path}: parameter file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ParameterError(f"{path}: cannot read parameter file ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(f"{path}: not valid TOML ({err})") from None
    fmt = doc.get("format")
    if fmt != PARAMS_FORMAT:
        raise ParameterError(f"{path}: format = {fmt!r}, expected {PARAMS_FORMAT!r}")
    src = str(path)
    dampers: dict[int, DamperParams] = {}
    std: dict[int, dict[str, float]] = {}
    for key, table in (doc.get("damper") or {}).items():
        try:
            n = int(key)
        except ValueError:
            raise ParameterError(f"{src}: [damper.{key}] is not a damper number") from None
        if n < 1 or not isinstance(table, dict):
            raise ParameterError(f"{src}: [damper.{key}] is not a damper table with a number >= 1")
        dampers[n] = _identified(table, f"{src} [damper.{n}]", required=True)
        if isinstance(table.get("std_error"), dict):
            std[n] = {k: float(v) for k, v in table["std_error"].items() if k in IDENTIFIED}
    if "mean" in doc:
        mean = _identified(doc["mean"], f"{src} [mean]", required=True)
    elif dampers:
        mean = jax.tree_util.tree_map(lambda *xs: jnp.mean(jnp.stack(xs)), *dampers.values())
    else:
        raise ParameterError(f"{src}: neither [mean] nor any [damper.N] table")
    tool = doc.get("lsdjax", {})
    constants = _table_to_module(DamperConstants, tool.get("damper_constants", {}), f"{src} [lsdjax.damper_constants]")
    vehicle = _table_to_module(VehicleParams, tool.get("vehicle", {}), f"{src} [lsdjax.vehicle]")
    smoothing = _table_to_module(Smoothing, tool.get("smoothing", {}), f"{src} [lsdjax.smoothing]")
    extra = {k: v for k, v in doc.items() if k not in ("format", "damper", "mean")}
    pset = ParameterSet(dampers, mean, std, constants, vehicle, smoothing, extra, src)
    validate(pset.parameters("mean"), where=src)
    return pset


def _module_table(module) -> dict[str, float]:
    return {f.name: float(getattr(module, f.name)) for f in dataclasses.fields(module)}


def parameter_set_to_toml(pset: ParameterSet) -> dict[str, Any]:
    """The TOML document (a dict) of a parameter set, in the lsd-params/1 layout."""
    doc: dict[str, Any] = {"format": PARAMS_FORMAT}
    for k, v in pset.extra.items():
        if k != "lsdjax":
            doc[k] = v
    doc["damper"] = {}
    for n in sorted(pset.dampers):
        table = _module_table(pset.dampers[n])
        if n in pset.std_error:
            table["std_error"] = dict(pset.std_error[n])
        doc["damper"][str(n)] = table
    doc["mean"] = _module_table(pset.mean)
    tool = dict(pset.extra.get("lsdjax", {}))
    tool["damper_constants"] = _module_table(pset.constants)
    tool["vehicle"] = _module_table(pset.vehicle)
    tool["smoothing"] = _module_table(pset.smoothing)
    doc["lsdjax"] = tool
    return doc


def save_parameter_set(pset: ParameterSet, path: "str | os.PathLike") -> None:
    """Write a parameter set atomically (temporary file, then rename)."""
    import tomli_w

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        tomli_w.dump(parameter_set_to_toml(pset), fh)
    os.replace(tmp, path)


def default_config_path() -> Path:
    """The bundled paper parameter set (``configs/paper.toml``), found beside the package or in the repo."""
    here = Path(__file__).resolve()
    for cand in (here.parent / "configs" / "paper.toml", here.parents[2] / "configs" / "paper.toml"):
        if cand.exists():
            return cand
    raise ParameterError("configs/paper.toml not found; pass --config")
