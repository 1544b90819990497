"""The public API and the house rules: flat names, callable jobs, one error hierarchy, no global
side effects on import, options checked before work, imports pointing one way."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lsdjax as L
from conftest import ROOT

SRC = ROOT / "src" / "lsdjax"
DATA = ROOT / "data" / "synthetic-campaign"


def test_every_public_name_resolves_and_dir_lists_them():
    missing = [n for n in L.__all__ if not hasattr(L, n)]
    assert not missing
    assert dir(L) == sorted(L.__all__ + ["__version__"])
    for job in ("identify", "diagnose", "sweep"):
        assert callable(getattr(L, job)) and getattr(L, job).__doc__


def test_diagnose_and_sweep_are_both_packages_and_functions():
    import lsdjax.diagnose as D
    import lsdjax.sweep as S

    assert D is L.diagnose and S is L.sweep
    assert D.Diagnosis is L.Diagnosis and S.Sweep is L.Sweep
    assert callable(D) and callable(S)
    assert "Locate where" in type(D).__call__.__doc__


def test_one_error_hierarchy():
    from lsdjax.data import PrepError

    for err in (L.RecordingError, PrepError, L.ParameterError, L.SolverError, L.FitError):
        assert issubclass(err, L.LsdjaxError)
    assert issubclass(L.ParameterError, ValueError)


def test_importing_lsdjax_changes_only_float64():
    """In a fresh interpreter (not a lsdjax command): x64 on, EQX_ON_ERROR untouched, matplotlib's backend untouched."""
    code = ("import os, json, matplotlib; before = matplotlib.get_backend(); import lsdjax, jax; "
            "print(json.dumps({'x64': jax.config.jax_enable_x64, 'eqx': os.environ.get('EQX_ON_ERROR'), "
            "'backend_same': matplotlib.get_backend() == before, 'rc_backend': str(matplotlib.rcParams._get_backend_or_none())}))")
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("EQX_ON_ERROR", "MPLBACKEND")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True, timeout=120)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["x64"] is True and got["eqx"] is None and got["backend_same"] is True


def test_parameter_set_replace(paper_set):
    new = paper_set.replace(vehicle={"upper_mass_kg": 50.0}).replace_damper(2, discharge_coefficient=0.7)
    assert float(new.vehicle.upper_mass_kg) == 50.0 and float(paper_set.vehicle.upper_mass_kg) != 50.0
    assert float(new.dampers[2].discharge_coefficient) == 0.7 and new.dampers.keys() == paper_set.dampers.keys()
    with pytest.raises(L.ParameterError, match="upper_mass_kg"):
        paper_set.replace(vehicle={"upper_mass_kgg": 50.0})


# ----------------------------------------------------------------------------- options checked first
@pytest.mark.parametrize("kwargs, words", [
    ({"window": 0}, "window 0"), ({"window": 30}, "window 30"), ({"starts": 0}, "starts 0"),
    ({"stages": ["qs", "fit"]}, "choose from"), ({"joint": True, "stages": ["qs"]}, "joint"),
    ({"joint_iterations": 0}, "joint_iterations 0"), ({"dampers": [7]}, "damper(s) [7]"), ({"dampers": "1,x"}, "expected all"),
    ({"gains": "yes"}, "gains 'yes'"), ({"calibrate": 1}, "calibrate 1"), ({"offsets": None}, "offsets None"),
])
def test_identify_rejects_bad_options_before_any_work(kwargs, words):
    with pytest.raises(L.LsdjaxError, match=None) as err:
        L.identify(DATA, progress=False, **kwargs)
    assert words in str(err.value)


def test_identify_names_a_missing_dataset(tmp_path):
    with pytest.raises(L.LsdjaxError) as err:
        L.identify(tmp_path / "nowhere", progress=False)
    assert "manifest.toml" in str(err.value)


@pytest.mark.parametrize("kwargs, words", [
    ({"max_iterations": 0}, "max_iterations 0"), ({"learn": "sometimes"}, "learn 'sometimes'"),
    ({"learn_steps": -1}, "learn_steps -1"), ({"effects": "air_relaese"}, "air_relaese"),
])
def test_diagnose_rejects_bad_options_before_any_work(kwargs, words):
    with pytest.raises(L.LsdjaxError) as err:
        L.diagnose(DATA, progress=False, **kwargs)
    assert words in str(err.value)


@pytest.mark.parametrize("job", ["identify", "diagnose"])
def test_a_checkpoint_folder_that_is_a_file_is_refused_by_name(job, tmp_path):
    blocker = tmp_path / "ck"
    blocker.write_text("a file")
    with pytest.raises(L.LsdjaxError) as err:
        getattr(L, job)(DATA, progress=False, checkpoint_dir=blocker)
    assert str(err.value) == f"checkpoint_dir {blocker}: is a file, not a folder"


def test_fit_cli_checks_options_before_touching_out(tmp_path):
    """``--window 0`` exits 2 with one line, and an earlier run's checkpoints stay where they are."""
    out = tmp_path / "fit"
    ck = out / ".checkpoints"
    ck.mkdir(parents=True)
    (ck / "meta.json").write_text(json.dumps({"fingerprint": "another run", "done": False}))
    (ck / "qs.pkl").write_bytes(b"saved progress")
    from lsdjax.fit.__main__ import main

    assert main(["--window", "0", "--out", str(out)]) == 2
    assert (ck / "qs.pkl").read_bytes() == b"saved progress"


# ----------------------------------------------------------------------------- the house
def _imports(path: Path):
    tree = ast.parse(path.read_text())
    pkg = path.relative_to(SRC.parent).with_suffix("").parts
    pkg = pkg[:-1] if pkg[-1] != "__init__" else pkg[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(pkg[: len(pkg) - node.level + 1])
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            yield mod, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []


def test_no_module_imports_another_packages_private_module():
    """``lsdjax.a._b`` is imported only from inside ``lsdjax.a`` (the top package's own ``lsdjax._x``
    from anywhere in it)."""
    bad = []
    for path in SRC.rglob("*.py"):
        here = ".".join(path.relative_to(SRC.parent).with_suffix("").parts)
        here_pkg = here.rsplit(".", 1)[0] if not here.endswith("__init__") else here.rsplit(".", 1)[0]
        for mod, names in _imports(path):
            targets = [mod] + [f"{mod}.{n}" for n in names]
            for t in targets:
                parts = t.split(".")
                if parts[0] != "lsdjax":
                    continue
                for i, p in enumerate(parts[1:], start=1):
                    owner = ".".join(parts[:i])
                    if p.startswith("_") and not p.startswith("__"):  # the first private part decides
                        if owner != "lsdjax" and not (here_pkg + ".").startswith(owner + "."):
                            bad.append(f"{path.relative_to(SRC)} imports {t}")
                        break
    assert not bad, sorted(set(bad))


def test_diffrax_is_touched_by_the_solver_only():
    """diffrax's solves, result codes and adjoints live in solver.py (and its Rosenbrock method); the local
    damper's input interpolant (diffrax.CubicInterpolation, a data structure) is the one other use."""
    allowed = {"solver.py", "_rosenbrock.py", "systems/local_damper.py"}
    users = sorted(str(p.relative_to(SRC)) for p in SRC.rglob("*.py")
                   if any(m.split(".")[0] == "diffrax" for m, _ in _imports(p)))
    assert set(users) <= allowed, users


def test_data_layer_and_physics_point_down_only():
    """data/ imports no JAX and nothing above it; physics/ and systems/ import no data, fit, diagnose, plots."""
    for path in (SRC / "data").rglob("*.py"):
        for mod, _ in _imports(path):
            assert mod.split(".")[0] not in ("jax", "equinox", "diffrax"), (path, mod)
            assert not (mod.startswith("lsdjax.") and mod.split(".")[1] not in ("data", "errors")), (path, mod)
    for sub in ("physics", "systems"):
        for path in (SRC / sub).rglob("*.py"):
            for mod, _ in _imports(path):
                if mod.startswith("lsdjax."):
                    assert mod.split(".")[1] in ("physics", "systems", "params", "errors", "_x64"), (path, mod)


def test_api_page_is_generated_from_the_current_docstrings():
    """docs/api.md is what docs/make_api.py writes from today's docstrings (rerun it after changing them)."""
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import make_api
    finally:
        sys.path.pop(0)
    assert make_api.main(["--check"]) == 0
    text = (ROOT / "docs" / "api.md").read_text()
    for name in ("L.identify(", "L.diagnose(", "L.sweep(", ".save("):
        assert name in text


def test_identification_plots_return_figures_without_a_path(tmp_path, paper_set):
    """A notebook gets a Figure; with a path the same figure is written and the path returned."""
    from lsdjax.fit import StageResult

    hist = np.array([[1e-3, 2e-3], [5e-4, 1e-3], [4e-4, 9e-4]])
    qs = StageResult("qs", L.fit.QS_NAMES, [1, 2], {1: {}, 2: {}}, {}, {}, {}, {}, 2, {}, 1, hist, {})
    ident = L.Identification(parameters=paper_set, std_errors={}, rrms={}, validation={}, stages={"qs": qs}, notes=[],
                             timings={}, dampers=[1, 2], dataset=L.load_dataset(DATA), options={"window": 31})
    fig = ident.plot_loss()
    ax = fig.axes[0]
    assert ax.get_xlabel() and ax.get_ylabel() and len(ax.get_lines()) == 2
    path = ident.plot_loss(tmp_path / "loss.png")
    assert path == tmp_path / "loss.png" and path.stat().st_size > 0
    with pytest.raises(L.LsdjaxError, match="validation stage was not run"):
        ident.plot_validation()
