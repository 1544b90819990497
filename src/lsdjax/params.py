"""Typed parameter pytrees with units in their names; TOML in and out.

Parameter *sets* live apart from models (as in PyBaMM): the configs in
``configs/`` hold the paper's Tables 1-4, and any ``params.toml`` written by
``lsdjax.fit`` (format ``lsd-params/1`` of ``shared/DATA_FORMAT.md``) can be
read in their place.  The eight identified damper parameters use exactly the
names of that format; everything else lives in tool tables
(``[lsdjax.damper_constants]``, ``[lsdjax.vehicle]``, ``[lsdjax.smoothing]``)
which other readers keep and ignore.

Values are validated on the way in (:func:`validate`): a value outside its
physical range raises :class:`ParameterError` naming the table and key, and so
does a key lsdjax does not know in a table it interprets (with the nearest
known name, so a misspelling is never silently ignored).  Copies with changed
values come from ``.replace`` (:meth:`ParameterSet.replace`,
:meth:`ParameterSet.replace_damper`, and ``.replace`` on every parameter table).
"""

from __future__ import annotations

from . import _x64  # noqa: F401  (float64)

import dataclasses
import difflib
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


def nearest(name: str, known) -> str:
    """`` (did you mean X?)`` for the known name closest to ``name``, or ``""`` when none is close."""
    close = difflib.get_close_matches(str(name), list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else ""


def _concrete(value) -> bool:
    """Whether ``value`` holds numbers now (not a JAX tracer inside jit/grad/vmap)."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(value))


class _Table(eqx.Module):
    """A table of named float64 parameters (one TOML table); adds :meth:`replace`."""

    def replace(self, **fields):
        """A copy with the named fields changed; an unknown name raises :class:`ParameterError`
        with the nearest known name, and a concrete value outside its physical range raises
        :class:`ParameterError` naming the field (traced values pass unchecked, so this works
        inside ``jax.jit``)."""
        known = [f.name for f in dataclasses.fields(self)]
        where = type(self).__name__
        for key, value in fields.items():
            if key not in known:
                raise ParameterError(f"{where}.replace: unknown field {key!r}{nearest(key, known)}")
            if _concrete(value):
                _check_value(where, key, value)
        return dataclasses.replace(self, **fields)


class DamperParams(_Table):
    """The eight identified parameters of one damper (Table 4; DATA_FORMAT names)."""

    air_content: jnp.ndarray = eqx.field(converter=_f, default=1.06e-3)
    liquid_bulk_modulus_Pa: jnp.ndarray = eqx.field(converter=_f, default=9.82e8)
    bulk_modulus_slope: jnp.ndarray = eqx.field(converter=_f, default=11.83)
    friction_rate_N_m: jnp.ndarray = eqx.field(converter=_f, default=4.37e5)
    friction_rate_slope_N_m_Pa: jnp.ndarray = eqx.field(converter=_f, default=4.21e-3)
    friction_threshold_m: jnp.ndarray = eqx.field(converter=_f, default=4.12e-4)
    stick_damping_N_s_m: jnp.ndarray = eqx.field(converter=_f, default=133.76)
    discharge_coefficient: jnp.ndarray = eqx.field(converter=_f, default=0.661)


class DamperConstants(_Table):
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


class VehicleParams(_Table):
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


class Smoothing(_Table):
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
        """A copy with the named sub-sets (``damper``, ``constants``, ``vehicle``,
        ``smoothing``) or identified damper keys (``discharge_coefficient=...``) replaced.

        Traceable and not range-checked (fits call it on trial points inside ``jax.jit``);
        :func:`validate` checks a result.  An unknown name raises :class:`ParameterError`
        with the nearest known name."""
        out = self
        for key, value in kw.items():
            if key in _SUBSETS:
                out = eqx.tree_at(lambda p, k=key: getattr(p, k), out, value)
            elif key in IDENTIFIED:
                out = eqx.tree_at(lambda p, k=key: getattr(p.damper, k), out, _f(value))
            else:
                raise ParameterError(f"Parameters.replace: unknown parameter {key!r}{nearest(key, _SUBSETS + IDENTIFIED)}")
        return out


_SUBSETS: tuple[str, ...] = ("damper", "constants", "vehicle", "smoothing")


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

    def replace(self, **changes) -> "ParameterSet":
        """A new set with fields replaced, like :func:`dataclasses.replace`, then validated.

        Keys are the fields (``dampers``, ``mean``, ``std_error``, ``constants``, ``vehicle``,
        ``smoothing``, ``extra``, ``source``).  ``mean``, ``constants``, ``vehicle`` and
        ``smoothing`` take the table itself or a mapping of the fields to change
        (``vehicle={"upper_mass_kg": 50.0}``); ``dampers`` takes ``{n: DamperParams or mapping}``,
        a mapping changing damper ``n``'s fields (or the mean set's, for a new ``n``).  The mean
        set is not recomputed.  Every damper set (and the mean) is validated with the fixed
        tables (:func:`validate`): an unknown name or an out-of-range value raises
        :class:`ParameterError` naming the table and field.
        """
        names = [f.name for f in dataclasses.fields(self)]
        new = {}
        for key, value in changes.items():
            if key not in names:
                raise ParameterError(f"ParameterSet.replace: unknown field {key!r}{nearest(key, names)}")
            current = getattr(self, key)
            if key in ("mean", "constants", "vehicle", "smoothing"):
                value = _merged(current, value, f"ParameterSet.replace {key}")
            elif key == "dampers":
                if not isinstance(value, Mapping):
                    raise ParameterError(f"ParameterSet.replace dampers: expected {{n: DamperParams}}, got {type(value).__name__}")
                value = {_damper_number(n): _merged(self.dampers.get(_damper_number(n), self.mean), d,
                                                    f"ParameterSet.replace dampers[{n}]")
                         for n, d in value.items()}
            new[key] = value
        out = dataclasses.replace(self, **new)
        out.check(where="ParameterSet.replace")
        return out

    def replace_damper(self, damper: "int | str", **fields) -> "ParameterSet":
        """A new set whose damper ``damper`` (a number, or ``"mean"``) has the named identified
        parameters changed, e.g. ``pset.replace_damper(2, discharge_coefficient=0.7)``; validated
        like :meth:`replace`.  A damper number the set lacks raises :class:`ParameterError`."""
        if damper == "mean":
            return self.replace(mean=fields)
        n = _damper_number(damper)
        if n not in self.dampers:
            raise ParameterError(f"{self.source or 'parameter set'}: no [damper.{n}] table (have {sorted(self.dampers)})")
        return self.replace(dampers={**self.dampers, n: fields})

    def check(self, where: str = "") -> None:
        """Validate every damper set and the mean set with the fixed tables (:func:`validate`)."""
        where = where or self.source or "parameter set"
        for n, d in sorted(self.dampers.items()):
            validate(Parameters(d, self.constants, self.vehicle, self.smoothing), where=f"{where} [damper.{n}]")
        validate(Parameters(self.mean, self.constants, self.vehicle, self.smoothing), where=f"{where} [mean]")


def _damper_number(n) -> int:
    """A damper number (an int >= 1, or its text) or a :class:`ParameterError`."""
    try:
        k = int(n)
    except (TypeError, ValueError):
        raise ParameterError(f"damper {n!r} is not a damper number") from None
    if isinstance(n, bool) or k < 1:
        raise ParameterError(f"damper {n!r} is not a damper number >= 1")
    return k


def _merged(current, value, where: str):
    """``value`` if it is a table of ``current``'s class, else ``current`` with the mapping's fields changed."""
    if isinstance(value, type(current)):
        return value
    if not isinstance(value, Mapping):
        raise ParameterError(f"{where}: expected a {type(current).__name__} or a mapping of its fields, "
                             f"got {type(value).__name__}")
    for key, v in value.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer, jnp.ndarray, np.ndarray)):
            raise ParameterError(f"{where}.{key} = {v!r} is not a number")
    try:
        return current.replace(**dict(value))
    except ParameterError as err:
        raise ParameterError(f"{where}: {err}") from None


# The tables lsdjax interprets in [lsdjax] (strict keys) and those it keeps as written (free-form).
_TOOL_TABLES = {"damper_constants": DamperConstants, "vehicle": VehicleParams, "smoothing": Smoothing}
_TOOL_FREE = ("mean_std_dev", "fit", "diagnose", "effects", "nuisances", "discovered")  # effects, discovered: checked by lsdjax.catalogue
_TOP_LEVEL = ("format", "source", "damper", "mean", "lsdjax")


def _unknown_keys(doc: Mapping[str, Any]) -> list[str]:
    """Every key of ``doc`` (an lsd-params/1 document) that lsdjax would ignore by mistake:
    ``[TABLE] key (did you mean X?)``.

    The tables lsdjax interprets are strict (``[damper.N]``, its ``std_error``, ``[mean]``,
    ``[lsdjax.damper_constants]``, ``[lsdjax.vehicle]``, ``[lsdjax.smoothing]``,
    ``[lsdjax.mean_std_dev]``).  The top level and ``[lsdjax]`` may carry other tools' or
    later versions' tables, which are kept; there a name is refused only when it is close to
    one lsdjax knows (``[lsdjax.vehicel]``) or when its table holds keys of a table lsdjax
    interprets there (identified parameters or damper numbers at the top level, ``[maen]``,
    ``[dampers.1]``; constants, vehicle or smoothing keys in ``[lsdjax]``), as a misspelling
    would otherwise silently drop a whole table.
    """
    bad: list[str] = []

    def strict(table, known, label):
        if isinstance(table, Mapping):
            bad.extend(f"[{label}] {k}{nearest(k, known)}" for k in table if k not in known)

    def lenient(table, known, label, telltale: dict):
        for k, v in table.items():
            if k in known:
                continue
            # a name close to a known one, or a table holding keys only a known table has
            hint = nearest(k, known) if difflib.get_close_matches(k, known, n=1, cutoff=0.75) else ""
            owners = sorted({telltale[str(x)] for x in v if str(x) in telltale}) if isinstance(v, Mapping) else []
            if not hint and owners:
                hint = f" (its keys belong in {' or '.join(owners)})"
            if hint:
                bad.append(f"[{label}] {k}{hint}" if label else f"{k}{hint}")

    lenient(doc, _TOP_LEVEL, "", {**{k: "[mean] or [damper.N]" for k in IDENTIFIED},
                                  **{str(n): "[damper.N]" for n in range(1, 100)}})
    dampers = doc.get("damper")
    for n, table in (dampers.items() if isinstance(dampers, Mapping) else ()):
        strict(table, IDENTIFIED + ("std_error",), f"damper.{n}")
        if isinstance(table, Mapping):
            strict(table.get("std_error"), IDENTIFIED, f"damper.{n}.std_error")
    strict(doc.get("mean"), IDENTIFIED, "mean")
    tool = doc.get("lsdjax")
    if isinstance(tool, Mapping):
        fields = {f.name: f"[lsdjax.{name}]" for name, cls in _TOOL_TABLES.items() for f in dataclasses.fields(cls)}
        lenient(tool, tuple(_TOOL_TABLES) + _TOOL_FREE, "lsdjax", fields)
        for name, cls in _TOOL_TABLES.items():
            strict(tool.get(name), [f.name for f in dataclasses.fields(cls)], f"lsdjax.{name}")
        strict(tool.get("mean_std_dev"), IDENTIFIED, "lsdjax.mean_std_dev")
    return bad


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
    except IsADirectoryError:
        raise ParameterError(f"{path}: is a folder, not a parameter file") from None
    except OSError as err:
        raise ParameterError(f"{path}: cannot read parameter file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise ParameterError(f"{path}: cannot read parameter file (not UTF-8: {err.reason} at byte {err.start})") from None
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(f"{path}: not valid TOML ({err})") from None
    fmt = doc.get("format")
    if fmt != PARAMS_FORMAT:
        raise ParameterError(f"{path}: format = {fmt!r}, expected {PARAMS_FORMAT!r}")
    src = str(path)
    bad = _unknown_keys(doc)
    if bad:  # before any other check, so a misspelled key is not reported as a missing one
        raise ParameterError(f"{src}: unknown key{'s' if len(bad) > 1 else ''} {'; '.join(bad)}")
    tool = doc.get("lsdjax", {})
    if not isinstance(tool, Mapping):
        raise ParameterError(f"{src}: lsdjax = {tool!r} is not a table")
    for name in _TOOL_TABLES:
        if not isinstance(tool.get(name, {}), Mapping):
            raise ParameterError(f"{src}: [lsdjax.{name}] is not a table")
    if not isinstance(doc.get("damper", {}), Mapping) or not isinstance(doc.get("mean", {}), Mapping):
        raise ParameterError(f"{src}: 'damper' and 'mean' must be tables ([damper.N], [mean])")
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
        if "std_error" in table:
            errs = table["std_error"]
            where = f"{src} [damper.{n}.std_error]"
            if not isinstance(errs, dict):
                raise ParameterError(f"{where}: expected a table of standard errors, got {errs!r}")
            for k, v in errs.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise ParameterError(f"{where}.{k} = {v!r} is not a standard error (a finite number >= 0)")
            std[n] = {k: float(v) for k, v in errs.items()}
    if "mean" in doc:
        mean = _identified(doc["mean"], f"{src} [mean]", required=True)
    elif dampers:
        mean = jax.tree_util.tree_map(lambda *xs: jnp.mean(jnp.stack(xs)), *dampers.values())
    else:
        raise ParameterError(f"{src}: neither [mean] nor any [damper.N] table")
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
