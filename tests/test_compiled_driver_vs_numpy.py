"""The compiled (numba) fast path of ``advance`` against the NumPy reference."""

from __future__ import annotations

import copy
import itertools
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("numba")

from piezohyd_gym.physics import choices as ch  # noqa: E402
from piezohyd_gym.physics import core  # noqa: E402
from piezohyd_gym.physics.core import CoreState, advance, initial_state  # noqa: E402
from piezohyd_gym.physics.integrators import STATE_SCALE  # noqa: E402
from piezohyd_gym.physics.model import (
    Plant,  # noqa: E402
    load_params,  # noqa: E402
)

DT = 2e-5  # [s] the environment's control step
AMBIENT = np.array([0.0, 300e3, 690e3])  # [Pa]
RTOL = 1e-9


def voltage_sequence(n_samples: int = 300) -> np.ndarray:
    """(T, 3): a 500 Hz pulse train 200 <-> 800 V, then a ramp to 1000 V; rows scaled."""
    t = np.arange(n_samples) * DT
    v = np.where((np.floor(t * 500.0 * 2.0) % 2) == 0, 800.0, 200.0)
    v[0] = 0.0
    k = (2 * n_samples) // 3
    v[k:] = np.linspace(200.0, 1000.0, n_samples - k)
    return v[:, None] * np.array([1.0, 0.9, 1.05])[None, :]


def _params(stack: str, kinematics: str, bulk: str, kinetic: bool = False):
    p = load_params()
    # the free sphere snaps through below the calibrated 406 kPa bias: run it at 200 kPa
    bias = 200e3 if kinematics == "free_sphere" else 406e3
    p = p.replace(
        stack={"model": stack},
        diaphragm={"kinematics": kinematics},
        fluid={"bulk_modulus_model": bulk},
        operating={"bias_pressure_pa": bias},
    )
    if kinetic:
        p = p.replace(hysteresis={"kinetic_time_s": 3e-5})
    return p


def _run_both(plant: Plant, method: str, substeps: int = 2, n_samples: int = 300):
    op = plant.operating_point(AMBIENT, n=3)
    a = b = initial_state(plant, op)
    worst = 0.0
    for v in voltage_sequence(n_samples):
        a = advance(plant, op, a, v, DT, substeps, method, backend="numpy")
        b = advance(plant, op, b, v, DT, substeps, method, backend="numba")
        _assert_close(a, b)
        worst = max(worst, float(np.max(np.abs(a.x - b.x) / (STATE_SCALE + np.abs(a.x)))))
    return a, b, worst


def _assert_close(a: CoreState, b: CoreState) -> None:
    # state-scale-aware absolute floor: RTOL times the typical magnitude of each state
    assert np.all(np.abs(b.x - a.x) <= RTOL * (np.abs(a.x) + STATE_SCALE[None, :])), (a.x, b.x)
    np.testing.assert_allclose(b.force_n, a.force_n, rtol=RTOL, atol=RTOL * 1.0)
    np.testing.assert_array_equal(b.voltage_v, a.voltage_v)
    if a.hysterons is None:
        assert b.hysterons is None
    else:
        np.testing.assert_allclose(b.hysterons, a.hysterons, rtol=RTOL, atol=RTOL * 1e5)


CASES = list(
    itertools.product(ch.METHOD.values, ch.STACK_MODEL.values, ch.KINEMATICS.values, ch.BULK_MODULUS_MODEL.values)
)


@pytest.mark.parametrize("method, stack, kinematics, bulk", CASES)
def test_numba_matches_numpy(method, stack, kinematics, bulk):
    plant = Plant(_params(stack, kinematics, bulk))
    a, b, worst = _run_both(plant, method)
    assert np.all(np.isfinite(a.x))
    # the run really moved the diaphragm (not a trivial rest-state comparison)
    op = plant.operating_point(AMBIENT, n=3)
    assert np.all(np.abs(a.x[:, 4] - op.x2_rest_m) > 1e-5)
    assert worst < RTOL


# Every combination of every choice table (plus the HEM's relay or kinetic form, a numeric
# switch: kinetic_time_s 0 or > 0, meaningful for the ferroelectric stack only), on a short
# random-walk drive: the numba path must agree with the NumPy reference in each.
HEM_FORMS = {"relay": 0.0, "kinetic": 3e-5}  # [s] kinetic_time_s
ALL_CHOICES = [
    combo
    for combo in itertools.product(
        ch.METHOD.values,
        ch.STACK_MODEL.values,
        ch.KINEMATICS.values,
        ch.BULK_MODULUS_MODEL.values,
        ch.BIAS_MODE.values,
        HEM_FORMS,
    )
    if combo[1] == "ferroelectric" or combo[5] == "relay"
]


def test_all_choice_tables_are_covered():
    # the product above covers every table of choices.py that the physics reads, except
    # [fluid] nozzle_inertance: the compiled path implements only its "none" (the 6-state
    # model, which every case here is) and refuses "slug" by name (tests/test_nozzle_inertance.py)
    # [fluid] nozzle_loss_model: every value by test_damping_options_match_numpy below
    # [thermal] model: not read by the core (the env steps the temperature around it, both
    # paths bit for bit: tests/test_env_thermal.py)
    assert {
        ch.METHOD,
        ch.STACK_MODEL,
        ch.KINEMATICS,
        ch.BULK_MODULUS_MODEL,
        ch.BIAS_MODE,
        ch.NOZZLE_INERTANCE,
        ch.NOZZLE_LOSS_MODEL,
        ch.THERMAL_MODEL,
    } == set(ch.PARAM_CHOICES) | {ch.METHOD}
    assert load_params().fluid.nozzle_inertance == "none"
    assert len(ALL_CHOICES) == len(ch.METHOD.values) * len(ch.KINEMATICS.values) * 2 * 2 * (1 + 2)
    assert ch.KINEMATICS.values == ("free_sphere", "clamped_cavity", "clamped_cavity_energy")


@pytest.mark.parametrize("method, stack, kinematics, bulk, bias_mode, hem", ALL_CHOICES)
def test_numba_matches_numpy_for_every_choice(method, stack, kinematics, bulk, bias_mode, hem):
    bias = 200e3 if kinematics == "free_sphere" else 406e3  # free sphere: below its snap
    p = load_params().replace(
        stack={"model": stack},
        diaphragm={"kinematics": kinematics},
        fluid={"bulk_modulus_model": bulk},
        operating={"bias_pressure_pa": bias, "bias_mode": bias_mode},
        hysteresis={"kinetic_time_s": HEM_FORMS[hem]},
    )
    plant = Plant(p)
    # an absolute bias loads the membrane with bias - P0: keep P0 below the bias
    amb = AMBIENT if bias_mode == "tracks_ambient" else np.array([0.0, 0.25, 0.5]) * bias
    op = plant.operating_point(amb, n=3)
    a, _ = _walk_both(plant, op, method, method + stack + kinematics + bulk + bias_mode + hem)
    assert np.all(np.isfinite(a.x))
    assert np.all(np.abs(a.x[:, 4] - op.x2_rest_m) > 1e-6)  # the drive moved the diaphragm


def _walk_both(plant, op, method, seed_text, steps=40):
    """A random-walk drive (seeded by ``seed_text``) on both paths, compared at every step;
    the NumPy path's final state and each row's largest diaphragm excursion from rest."""
    rng = np.random.default_rng(sum(map(ord, seed_text)))
    a = b = initial_state(plant, op)
    v = np.zeros(op.n)
    moved = np.zeros(op.n)
    for _ in range(steps):
        v = np.clip(v + rng.uniform(-100.0, 150.0, op.n), 0.0, 1000.0)  # [V] random walk
        a = advance(plant, op, a, v, DT, 2, method, backend="numpy")
        b = advance(plant, op, b, v, DT, 2, method, backend="numba")
        _assert_close(a, b)
        moved = np.maximum(moved, np.abs(a.x[:, 4] - op.x2_rest_m))
    return a, moved


#: the damping options (docs/design/damping.md), each alone and all together
DAMPING = {
    "rubber_loss": ({"rubber_loss_factor": 0.3}, {}),
    "oil_added_mass": ({"oil_added_mass_coefficient": 8.0 / 3.0}, {}),
    "quadratic_nozzle": ({}, {"nozzle_loss_model": "quadratic"}),
    "all": ({"rubber_loss_factor": 0.2, "oil_added_mass_coefficient": 8.0 / 3.0}, {"nozzle_loss_model": "quadratic"}),
}


@pytest.mark.parametrize("option", DAMPING)
@pytest.mark.parametrize("method", ch.METHOD.values)
def test_damping_options_match_numpy(method, option):
    """Each damping option, every integrator, with device variation (the rubber's damper is
    per row: the membrane's stiffness at each row's rest point)."""
    dia, fluid = DAMPING[option]
    plant = Plant(load_params().replace(diaphragm=dia, fluid=fluid))
    op = plant.operating_point(
        AMBIENT, n=3, variation={"ogden_modulus_scale": np.array([0.9, 1.0, 1.2]), "damping_scale": 1.3}
    )
    _, moved = _walk_both(plant, op, method, method + option)
    assert np.all(moved > 1e-5)  # the drive moved every diaphragm


def test_rubber_loss_needs_the_operating_point():
    from piezohyd_gym.physics.compiled import driver as fast

    plant = Plant(load_params().replace(diaphragm={"rubber_loss_factor": 0.1}))
    op = plant.operating_point(0.0, n=1)
    s = initial_state(plant, op)
    with pytest.raises(ValueError, match=r"rubber_loss_factor > 0 needs the operating point"):
        fast.advance_arrays(plant, s.x, s.hysterons, s.force_n, np.ones(1), op.ambient_pa, op.rest_pa, DT, 1, "trbdf2")


def _corrupt(params, choice, value):
    """A copy of ``params`` whose ``choice`` field is ``value``, bypassing validation."""
    sec = copy.copy(getattr(params, choice.section))
    object.__setattr__(sec, choice.field, value)
    out = copy.copy(params)
    object.__setattr__(out, choice.section, sec)
    return out


@pytest.mark.parametrize(
    "choice", [ch.STACK_MODEL, ch.KINEMATICS, ch.BULK_MODULUS_MODEL, ch.NOZZLE_LOSS_MODEL], ids=lambda c: c.key
)
def test_packing_refuses_an_unknown_choice(choice):
    """No silent default: a value outside the table raises, naming the key and the values."""
    from piezohyd_gym.physics.compiled.pack import pack

    plant = Plant(load_params())
    plant.params = _corrupt(plant.params, choice, "bogus")  # as if validation were bypassed
    with pytest.raises(ValueError) as err:
        pack(plant)
    assert str(err.value) == f"{choice.key} must be one of {choice.values}, got 'bogus'"


def test_fast_driver_refuses_an_unknown_method():
    from piezohyd_gym.physics.compiled import driver as fast

    plant = Plant(load_params())
    op = plant.operating_point(0.0, n=1)
    s = initial_state(plant, op)
    with pytest.raises(
        ValueError,
        match=r"^method must be one of \('trbdf2', 'ros2', 'crank_nicolson', "
        r"'backward_euler'\), got 'rk4'$",
    ):
        fast.advance_arrays(plant, s.x, s.hysterons, s.force_n, np.ones(1), op.ambient_pa, op.rest_pa, DT, 1, "rk4")


def test_kernel_codes_come_from_the_tables():
    from piezohyd_gym.physics.compiled import layout

    assert layout.METHOD_CODES == {m: i for i, m in enumerate(ch.METHOD.values)}
    assert (layout.KIN_FREE_SPHERE, layout.KIN_CLAMPED_CAVITY, layout.KIN_CLAMPED_ENERGY) == tuple(
        ch.KINEMATICS.values.index(v) for v in ("free_sphere", "clamped_cavity", "clamped_cavity_energy")
    )
    assert (layout.STACK_LINEAR, layout.STACK_FERRO) == tuple(
        ch.STACK_MODEL.values.index(v) for v in ("linear", "ferroelectric")
    )


@pytest.mark.parametrize("kinematics", ["clamped_cavity", "clamped_cavity_energy"])
@pytest.mark.parametrize("method", ["trbdf2", "ros2"])
def test_numba_matches_numpy_kinetic_hem_and_substeps(method, kinematics):
    plant = Plant(_params("ferroelectric", kinematics, "entrained_air", kinetic=True))
    for substeps in (1, 3):
        _run_both(plant, method, substeps=substeps, n_samples=120)


def test_outputs_are_fresh_arrays_and_inputs_untouched():
    plant = Plant(load_params())
    op = plant.operating_point(AMBIENT, n=3)
    s0 = initial_state(plant, op)
    x0, h0 = s0.x.copy(), s0.hysterons.copy()
    v = np.array([500.0, 600.0, 700.0])
    s1 = advance(plant, op, s0, v, DT, 2, backend="numba")
    np.testing.assert_array_equal(s0.x, x0)
    np.testing.assert_array_equal(s0.hysterons, h0)
    assert not np.shares_memory(s1.x, s0.x) and not np.shares_memory(s1.hysterons, s0.hysterons)
    assert s1.x.shape == (3, 6) and s1.hysterons.shape == h0.shape and s1.force_n.shape == (3,)


@pytest.mark.slow
def test_parallel_driver_matches_serial():
    """The threaded driver, forced with ``parallel=True`` on a small batch (independent of
    ``PIEZOHYD_PARALLEL_MIN_N``, which the README suggests raising on loaded machines),
    gives bit-identical results to the serial one.  n is not a multiple of the chunk count
    so the chunks have unequal sizes."""
    from numba import get_num_threads

    from piezohyd_gym.physics.compiled import driver as fast

    plant = Plant(load_params())
    n = 4 * get_num_threads() + 37
    op = plant.operating_point(np.linspace(0.0, 690e3, n), n=n)
    s = initial_state(plant, op)
    rng = np.random.default_rng(0)
    for _ in range(5):
        v = rng.uniform(0.0, 1000.0, n)
        args = (plant, s.x, s.hysterons, s.force_n, v, op.ambient_pa, op.rest_pa, DT, 2, "trbdf2")
        xs, hs, fs = fast.advance_arrays(*args, parallel=False)
        xp, hp, fp = fast.advance_arrays(*args, parallel=True)
        np.testing.assert_array_equal(xs, xp)
        np.testing.assert_array_equal(hs, hp)
        np.testing.assert_array_equal(fs, fp)
        s = CoreState(x=xs, hysterons=hs, voltage_v=v, force_n=fs)
    ref = advance(plant, op, s, v, DT, 2, backend="numpy")
    fst = advance(plant, op, s, v, DT, 2)  # default backend: numba when installed
    _assert_close(ref, fst)


def test_backend_keyword_selects_numpy(monkeypatch):
    from piezohyd_gym.physics.compiled import driver as fast

    plant = Plant(load_params())
    op = plant.operating_point(0.0, n=1)
    s = initial_state(plant, op)

    def boom(*a, **k):
        raise AssertionError("the numba kernel was called")

    monkeypatch.setattr(fast, "advance_arrays", boom)
    monkeypatch.setattr(core, "_fast", fast)
    advance(plant, op, s, np.array([100.0]), DT, 2, backend="numpy")  # must not call numba
    with pytest.raises(AssertionError, match="numba kernel"):
        advance(plant, op, s, np.array([100.0]), DT, 2, backend="numba")
    monkeypatch.setattr(core, "BACKEND", "numpy")
    advance(plant, op, s, np.array([100.0]), DT, 2)  # module default numpy
    assert core.resolve_backend() == "numpy"
    with pytest.raises(ValueError, match=r"backend must be one of \('auto', 'numpy', 'numba'\), got 'cuda'"):
        advance(plant, op, s, np.array([100.0]), DT, 2, backend="cuda")


@pytest.mark.parametrize("value, expected", [("numpy", "numpy"), ("numba", "numba"), ("auto", "numba")])
def test_environment_variable_selects_backend(value, expected):
    code = (
        "import sys\n"
        "from piezohyd_gym.physics import core\n"
        "print(core.BACKEND, core.resolve_backend())\n"
        "import numpy as np\n"
        "from piezohyd_gym.simulate import simulate\n"
        "simulate(np.linspace(0, 500, 5), 2e-5)\n"
        "print('fast' if 'piezohyd_gym.physics.compiled.driver' in sys.modules else 'nofast')\n"
    )
    env = dict(os.environ, PIEZOHYD_BACKEND=value)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, timeout=120
    ).stdout.split()
    assert out[0] == value and out[1] == expected
    assert out[2] == ("fast" if expected == "numba" else "nofast")


def test_nan_propagates_per_row_and_shapes_are_checked():
    from piezohyd_gym.physics.compiled import driver as fast

    plant = Plant(load_params())
    op = plant.operating_point(0.0, n=2)
    s = initial_state(plant, op)
    x = s.x.copy()
    x[1, 2] = np.nan  # NaN propagates in its own row, no exception (as np.linalg.solve)
    xn, _, _ = fast.advance_arrays(
        plant, x, s.hysterons, s.force_n, np.array([1.0, 1.0]), op.ambient_pa, op.rest_pa, DT, 2, "trbdf2"
    )
    assert np.all(np.isfinite(xn[0])) and not np.all(np.isfinite(xn[1]))
    with pytest.raises(ValueError):
        fast.advance_arrays(
            plant, x, s.hysterons, s.force_n, np.array([1.0]), op.ambient_pa, op.rest_pa, DT, 2, "trbdf2"
        )


def test_zero_pivot_is_reported_as_singular():
    """W = I - c J with J = I / c is exactly zero: the factorization reports it (and
    advance_arrays turns that into numpy.linalg.LinAlgError, as np.linalg.solve)."""
    from piezohyd_gym.physics.compiled import actuator

    W = np.empty((6, 6))
    piv = np.empty(6, np.int64)
    assert not actuator._factor(np.eye(6), 1.0, np.ones((6, 6)), W, piv)
    J = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert actuator._factor(J, 0.1, np.ones((6, 6)), W, piv)
    # the diagonal holds the reciprocal pivots (what _solve multiplies by)
    np.testing.assert_allclose(np.diag(W), 1.0 / (1.0 - 0.1 * np.diag(J)))


def test_numba_caches_are_keyed_on_every_source_compiled_in():
    """numba keys a cached kernel on its own file only (numba issue 6845): the compiled core's
    and the fused step's kernels carry the hash of the modules whose constants they bake in, so
    an edit there (a choice code, the TR-BDF2 gamma, a seat regime code, a layout slot)
    recompiles them."""
    import importlib

    from piezohyd_gym.envs.compiled import kernels as fused_kernels
    from piezohyd_gym.envs.compiled import layout as fused_layout
    from piezohyd_gym.envs.compiled import stepper as fused
    from piezohyd_gym.physics.compiled import cache
    from piezohyd_gym.physics.compiled import driver as fast

    deps = [importlib.import_module(m) for m in cache.CACHE_SOURCES]
    assert {
        f"piezohyd_gym.physics.{m}" for m in ("choices", "integrators", "valve", "compiled.batch", "compiled.layout")
    } <= set(cache.CACHE_SOURCES)
    own = fast.own_dispatchers()  # the drivers', the per-actuator and the batch kernels'
    assert len(own) >= 10
    assert any(d.__name__ == "advance_block" for d in own)
    tag = cache.source_tag((fast, *deps))
    assert tag == fast.core_cache_tag()
    assert all(d._cache._source_tag == tag for d in own)
    fused._kernels()
    ftag = cache.source_tag((fast, fused_layout, *deps))
    for name in ("env_chunk", "env_serial", "env_parallel"):
        assert getattr(fused_kernels, name)._cache._source_tag == ftag
    # the tag is in the index key itself, and a different tag gives a different key
    d = own[0]
    sig = d.signatures[0] if d.signatures else ()
    key = d._cache._index_key(sig, d.targetctx.codegen())
    assert key[1] == tag
    assert cache.key_cache_on_sources([d], "other") == 1
    assert d._cache._index_key(sig, d.targetctx.codegen())[1] == "other"
    assert cache.key_cache_on_sources([d], tag) == 1  # restored
    assert d._cache._index_key(sig, d.targetctx.codegen()) == key


@pytest.mark.slow
def test_a_cold_cache_is_told_from_the_index_without_compiling(tmp_path):
    """is_cold reads the dispatcher's cache index: cold before the first compile, warm in a
    later process on the filled cache with the same source tag, cold again with another tag
    (what an edit of a source compiled in gives)."""
    import subprocess
    import sys

    (tmp_path / "tiny_kernel.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n"
    )
    code = (
        "import sys\n"
        f"sys.path.insert(0, {str(tmp_path)!r})\n"
        "import tiny_kernel\n"
        "from piezohyd_gym.physics.compiled import cache\n"
        "cache.key_cache_on_sources([tiny_kernel.twice], sys.argv[1])\n"
        "cold = cache.is_cold(tiny_kernel.twice)\n"
        "tiny_kernel.twice(1.0)\n"
        "print(cold, cache.is_cold(tiny_kernel.twice))\n"
    )

    def run(tag):
        r = subprocess.run([sys.executable, "-c", code, tag], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        return r.stdout.split()

    assert run("A") == ["True", "False"]  # empty cache; compiled in the process
    assert run("A") == ["False", "False"]  # the index holds tag A
    assert run("B") == ["True", "False"]  # another source tag: a compile


def test_the_compile_notice_is_printed_once_per_process_and_kernel_set(monkeypatch, capsys):
    from piezohyd_gym.physics.compiled import cache
    from piezohyd_gym.physics.compiled import driver as fast

    monkeypatch.setattr(cache, "_noticed", set())
    monkeypatch.setattr(cache, "is_cold", lambda d: True)
    assert cache.notice_if_cold(fast.own_dispatchers()[:1], "physics kernels")
    assert not cache.notice_if_cold(fast.own_dispatchers()[:1], "physics kernels")
    assert cache.notice_if_cold(fast.own_dispatchers()[:1], "env step kernels")  # the other set: its own line
    err = capsys.readouterr().err
    assert err == "".join(
        cache.COMPILE_NOTICE.format(what=w, minutes=1) + "\n" for w in ("physics kernels", "env step kernels")
    )
    monkeypatch.setattr(cache, "_noticed", set())
    monkeypatch.setattr(cache, "is_cold", lambda d: False)
    assert not cache.notice_if_cold(fast.own_dispatchers()[:1])
    assert capsys.readouterr().err == ""
