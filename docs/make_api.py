"""Write docs/api.md, the API page, from the docstrings of lsdjax's public names.

    python docs/make_api.py          # rewrite docs/api.md
    python docs/make_api.py --check  # exit 1 if docs/api.md is out of date (tests/test_api.py runs this)
"""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

SECTIONS = [
    ("The three jobs", ["identify", "Identification", "diagnose", "Diagnosis", "sweep", "Sweep"]),
    ("Simulation", ["Simulation", "headline_numbers", "DamperModel", "Landing", "LocalDamper", "QuasiStatic"]),
    ("Solver", ["solve", "check", "Solution", "SolverConfig", "LANDING_SOLVER", "ROS34PW2"]),
    ("Parameters", ["ParameterSet", "Parameters", "DamperParams", "DamperConstants", "VehicleParams", "Smoothing",
                    "load_parameter_set", "save_parameter_set", "validate"]),
    ("Data", ["Dataset", "load_dataset"]),
    ("Errors", ["LsdjaxError", "ParameterError", "SolverError", "RecordingError", "FitError"]),
    ("Settings", ["enable_compilation_cache"]),
]

METHODS = {"Identification": ["save", "summary", "figures", "plot_quasi_static", "plot_local", "plot_validation", "plot_loss"],
           "Diagnosis": ["save", "located", "model", "baseline", "found_effects"],
           "ParameterSet": ["parameters", "replace", "replace_damper"],
           "Simulation": ["drop", "quasi_static", "local_damper"]}


def _signature(obj) -> str:
    target = type(obj).__call__ if type(obj).__name__ == "_CallableModule" else obj
    try:
        sig = str(inspect.signature(getattr(target, "__wrapped__", None) or _function_of(obj) or target))
    except (TypeError, ValueError):
        return ""
    return sig.replace("(self, ", "(").replace("(self)", "()")


def _function_of(obj):
    """The function a callable package stands for (``lsdjax.diagnose`` -> ``lsdjax.diagnose.diagnose``)."""
    if type(obj).__name__ == "_CallableModule":
        return getattr(obj, obj.__name__.rsplit(".", 1)[1])
    return None


def _doc(obj) -> str:
    fn = _function_of(obj)
    return inspect.cleandoc((fn or obj).__doc__ or "(no docstring)")


def render() -> str:
    import lsdjax as L

    lines = ["# lsdjax API", "", "Generated from the docstrings by `python docs/make_api.py`; do not edit by hand.", "",
             "```python", "import lsdjax as L", "```", ""]
    for title, names in SECTIONS:
        lines += [f"## {title}", ""]
        for name in names:
            obj = getattr(L, name)
            kind = "class" if inspect.isclass(obj) else ("function" if callable(obj) else "value")
            sig = _signature(obj) if kind != "value" else ""
            lines += [f"### `L.{name}{sig}`", "", f"*{kind}*", "", _doc(obj) if kind != "value" else f"`{obj!r}`", ""]
            for m in METHODS.get(name, []):
                attr = getattr(obj, m, None)
                if attr is None:
                    continue
                if isinstance(attr, property):
                    lines += [f"- **`.{m}`** (property): " + inspect.cleandoc(attr.__doc__ or "").replace("\n", " "), ""]
                else:
                    lines += [f"- **`.{m}{_signature(attr)}`**: " + inspect.cleandoc(attr.__doc__ or "").replace("\n", " "), ""]
    return "\n".join(lines).rstrip() + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    text = render()
    path = HERE / "api.md"
    if "--check" in argv:
        if not path.exists() or path.read_text() != text:
            print("docs/api.md is out of date: run python docs/make_api.py", file=sys.stderr)
            return 1
        return 0
    path.write_text(text)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
