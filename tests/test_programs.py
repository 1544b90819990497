"""lsdjax.programs: traced programs kept on disk give jax.jit's answers, and a key that changes with
everything the program holds (its closure's values, the argument shapes, the source)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lsdjax import programs

from conftest import ROOT


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh program folder; this test module's functions may be keyed (as lsdjax's are)."""
    folder = tmp_path / "programs"
    monkeypatch.setenv("LSDJAX_PROGRAM_CACHE", str(folder))
    monkeypatch.setattr(programs, "_TRUSTED", programs._TRUSTED + (__name__.split(".")[0],))
    return folder


@pytest.fixture
def exports(monkeypatch):
    """Counts the calls of jax.export.export (a trace each)."""
    calls = []
    real = jax.export.export

    def counting(fn, *a, **k):
        calls.append(fn)
        return real(fn, *a, **k)

    monkeypatch.setattr(jax.export, "export", counting)
    return calls


def make(scale):
    c = jnp.asarray(scale)

    def f(x, args):
        y = jnp.sin(x * c) + args["b"]
        return {"y": y, "s": jnp.sum(y * y)}, (x.shape[0],)

    return f


def inputs(n=5):
    x = np.linspace(0.0, 1.0, n)
    return x, {"b": np.arange(n, dtype=np.float64)}


def same(a, b):
    for u, v in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def test_a_loaded_program_gives_jits_answer_without_tracing(cache, exports):
    f = make(1.3)
    want = jax.jit(f)(*inputs())
    same(programs.jit(f)(*inputs()), want)
    assert len(exports) == 1 and len(list(cache.glob("*.jaxexport"))) == 1
    # a new Program (as a new process makes) loads the entry: no export, the same answer
    same(programs.jit(make(1.3))(*inputs()), want)
    assert len(exports) == 1


def test_the_key_changes_with_the_closures_values(cache, exports):
    a, b = programs.jit(make(1.3)), programs.jit(make(2.0))
    same(a(*inputs()), jax.jit(make(1.3))(*inputs()))
    same(b(*inputs()), jax.jit(make(2.0))(*inputs()))
    assert len(exports) == 2 and len(list(cache.glob("*.jaxexport"))) == 2


def test_the_key_changes_with_the_argument_shapes(cache, exports):
    p = programs.jit(make(1.3))
    same(p(*inputs(5)), jax.jit(make(1.3))(*inputs(5)))
    same(p(*inputs(7)), jax.jit(make(1.3))(*inputs(7)))
    p(*inputs(5))  # held in memory: no third export
    assert len(exports) == 2 and len(list(cache.glob("*.jaxexport"))) == 2


def test_a_python_scalar_argument_is_traced_not_keyed_by_value(cache, exports):
    def g(x, s):
        return x * s

    p = programs.jit(g)
    np.testing.assert_array_equal(p(np.ones(3), 2.0), 2.0 * np.ones(3))
    np.testing.assert_array_equal(p(np.ones(3), 3.0), 3.0 * np.ones(3))
    assert len(exports) == 1


def test_the_key_changes_with_the_source(cache, exports, monkeypatch):
    programs.jit(make(1.3))(*inputs())
    monkeypatch.setattr(programs, "_environment_digest", lambda: "another version of lsdjax")
    programs.jit(make(1.3))(*inputs())
    assert len(exports) == 2 and len(list(cache.glob("*.jaxexport"))) == 2


class Holder:  # a plain object: the walk cannot say what it holds
    scale = 1.3


def test_a_function_holding_an_unknown_object_gets_no_entry(cache, exports):
    h = Holder()

    def f(x, args):
        return jnp.sin(x * h.scale) + args["b"]

    assert "Holder" in programs.explain(f)
    np.testing.assert_array_equal(programs.jit(f)(*inputs()), jax.jit(f)(*inputs()))
    assert not exports and not cache.exists()


def test_a_function_from_outside_lsdjax_gets_no_entry(tmp_path, monkeypatch, exports):
    monkeypatch.setenv("LSDJAX_PROGRAM_CACHE", str(tmp_path / "programs"))  # this module is not trusted here
    f = make(1.3)
    assert programs.explain(f) is not None
    same(programs.jit(f)(*inputs()), jax.jit(f)(*inputs()))
    assert not exports and not (tmp_path / "programs").exists()


def test_a_program_jax_export_refuses_is_jitted_and_not_exported_again(cache, exports):
    def f(x, args):
        jax.debug.callback(lambda v: None, x)  # a host callback: jax.export refuses it
        return jnp.sin(x) + args["b"]

    p = programs.jit(f)
    np.testing.assert_array_equal(p(*inputs(5)), jnp.sin(inputs(5)[0]) + inputs(5)[1]["b"])
    np.testing.assert_array_equal(p(*inputs(7)), jnp.sin(inputs(7)[0]) + inputs(7)[1]["b"])
    assert len(exports) == 1 and not list(cache.glob("*.jaxexport"))


def test_a_damaged_entry_is_traced_again_and_replaced(cache, exports):
    programs.jit(make(1.3))(*inputs())
    (entry,) = cache.glob("*.jaxexport")
    entry.write_bytes(b"not a program")
    same(programs.jit(make(1.3))(*inputs()), jax.jit(make(1.3))(*inputs()))
    assert len(exports) == 2
    jax.export.deserialize(bytearray(entry.read_bytes()))  # whole again


def test_off_means_no_folder(tmp_path, monkeypatch, exports):
    monkeypatch.setenv("LSDJAX_PROGRAM_CACHE", "off")
    monkeypatch.setattr(programs, "_TRUSTED", programs._TRUSTED + (__name__.split(".")[0],))
    assert programs.cache_dir() is None
    same(programs.jit(make(1.3))(*inputs()), jax.jit(make(1.3))(*inputs()))
    assert not exports


def test_the_folder_follows_jaxs_compilation_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("LSDJAX_PROGRAM_CACHE", raising=False)
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "jax"))
    try:
        assert programs.cache_dir() == tmp_path / "jax-programs"
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


class Captured(Exception):
    pass


@pytest.mark.parametrize("stage", ["qs", "drop"])
def test_the_identifications_programs_can_be_keyed(stage, paper_set, monkeypatch):
    """The Levenberg-Marquardt step and cost of the fit's stages, made by lsdjax from the bundled campaign:
    every value they hold is describable (else every process would trace them again)."""
    import lsdjax as L
    from lsdjax.fit import _stages as S
    from lsdjax.optimize import _make_step

    seen = []

    def capture(residual, *a, **k):
        seen.append(residual)
        raise Captured

    monkeypatch.setattr(S, "levenberg_marquardt", capture)
    ds = L.load_dataset(ROOT / "data" / "synthetic-campaign")
    base = paper_set.parameters("mean")
    with pytest.raises(Captured):
        if stage == "qs":
            S.qs_stage(ds, [1, 2], base)
        else:
            qs = S.StageResult("qs", S.T.QS_NAMES, [1, 2], {}, {}, {}, {}, {}, 0, {}, 1, np.zeros((1, 0)), {})
            S.drop_stage(ds, [1, 2], base, qs)
    step, cost = _make_step(seen[0], 1e-7)
    assert programs.explain(step.fn) is None and programs.explain(cost.fn) is None


def test_the_diagnosis_programs_can_be_keyed():
    from lsdjax.diagnose import _problem as P
    from lsdjax.diagnose import _select as Sel
    from lsdjax.optimize import _make_step

    step, _ = _make_step(Sel._residual_fn(P.Layout.of(("body_flexibility", "compliant_ground"))), 1e-5)
    assert programs.explain(step.fn) is None
    assert programs.explain(Sel._channels_fn(P.Layout.of(("body_flexibility",))).fn) is None


def test_the_folder_is_pruned_to_its_budget_least_recently_used_first(cache):
    """Over budget, the oldest entries go until the folder holds at most 80 % of it; under budget, or
    without one, nothing is removed."""
    import os

    cache.mkdir(parents=True)
    for i in range(10):
        p = cache / f"e{i}.jaxexport"
        p.write_bytes(b"x" * 1000)
        os.utime(p, (1000.0 + i, 1000.0 + i))
    assert programs.prune(cache, 20_000) == [] and programs.prune(cache, None) == []
    gone = programs.prune(cache, 9_000)
    assert [p.name for p in gone] == ["e0.jaxexport", "e1.jaxexport", "e2.jaxexport"]
    assert sorted(p.name for p in cache.glob("*.jaxexport")) == [f"e{i}.jaxexport" for i in range(3, 10)]


def test_a_loaded_entry_counts_as_just_used_and_a_write_prunes_to_the_budget(cache, monkeypatch):
    """An entry loaded by a later process is touched, so it outlives older ones when the next write
    prunes the folder to ``$LSDJAX_CACHE_MAX_GB``."""
    import os

    programs.jit(make(0.7))(*inputs())
    (entry,) = list(cache.glob("*.jaxexport"))
    assert entry.stat().st_size < 100_000
    os.utime(entry, (500.0, 500.0))
    for i in range(7):  # older than the entry was made to look, newer than 500
        p = cache / f"e{i}.jaxexport"
        p.write_bytes(b"x" * 100_000)
        os.utime(p, (1000.0 + i, 1000.0 + i))
    programs.jit(make(0.7))(*inputs())  # a new Program: loaded from the folder, and touched
    assert entry.stat().st_mtime > 1e9
    monkeypatch.setenv("LSDJAX_CACHE_MAX_GB", "0.0004")  # 400 kB: the next write prunes to 320 kB
    programs.jit(make(0.9))(*inputs())
    left = {p.name for p in cache.glob("*.jaxexport")}
    assert entry.name in left and len(left - {entry.name}) >= 1
    assert "e0.jaxexport" not in left and "e6.jaxexport" in left
    assert sum(p.stat().st_size for p in cache.glob("*.jaxexport")) <= 320_000


@pytest.mark.parametrize("value, budget", [("", 2_000_000_000), ("0", None), ("0.5", 500_000_000), (" 3 ", 3_000_000_000)])
def test_the_budget_is_read_from_the_environment(monkeypatch, value, budget):
    monkeypatch.setenv("LSDJAX_CACHE_MAX_GB", value)
    assert programs.cache_budget_bytes() == budget


@pytest.mark.parametrize("value", ["lots", "-1", "inf", "nan"])
def test_a_bad_budget_is_refused_naming_the_variable(monkeypatch, value):
    from lsdjax import LsdjaxError

    monkeypatch.setenv("LSDJAX_CACHE_MAX_GB", value)
    with pytest.raises(LsdjaxError, match="LSDJAX_CACHE_MAX_GB"):
        programs.cache_budget_bytes()
