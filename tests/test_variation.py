"""Per-actuator plant variation (physics/variation.py) through the batched core.

The key check: a row of a varied batch behaves exactly like a separately built parameter
set with that row's values (both backends), and the nominal variation is the unvaried core.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezohyd_gym.physics.core import advance, initial_state
from piezohyd_gym.physics.integrators import STATE_SCALE
from piezohyd_gym.physics.model import Plant, load_params, rhs_jac
from piezohyd_gym.physics.variation import VARIED, Variation

DT = 2e-5  # [s] env step
AMB = np.array([0.0, 300e3, 690e3])  # [Pa]


def _drive(n_samples=150):
    """(T,) volts: pulses 200 <-> 800 V at 500 Hz, then a ramp to 1000 V."""
    t = np.arange(n_samples) * DT
    v = np.where((np.floor(t * 1000.0) % 2) == 0, 800.0, 200.0)
    v[0] = 0.0
    k = (2 * n_samples) // 3
    v[k:] = np.linspace(200.0, 1000.0, n_samples - k)
    return v


def _run(plant, op, backend, n_samples=150, substeps=4, method="trbdf2"):
    s = initial_state(plant, op)
    xs = []
    for v in _drive(n_samples):
        s = advance(plant, op, s, np.full(op.n, v), DT, substeps, method, backend=backend)
        xs.append(s.x)
    return np.array(xs), s


def _close(a, b, _unused=0):
    return np.max(np.abs(a - b) / (np.abs(a) + STATE_SCALE))


BASE = load_params()  # calibrated: ferroelectric stack, clamped cavity


def _scaled_params(name, value):
    """The parameter set that row value ``value`` of parameter ``name`` stands for."""
    f, d, s, h = BASE.fluid, BASE.diaphragm, BASE.stack, BASE.hysteresis
    return {
        "oil_volume_scale": lambda: BASE.replace(
            fluid={
                "chamber1_volume_m3": f.chamber1_volume_m3 * value,
                "chamber2_volume_m3": f.chamber2_volume_m3 * value,
            }
        ),
        "ogden_modulus_scale": lambda: BASE.replace(diaphragm={"ogden_mu_pa": tuple(m * value for m in d.ogden_mu_pa)}),
        "damping_scale": lambda: BASE.replace(
            stack={"damping_n_s_per_m": s.damping_n_s_per_m * value},
            diaphragm={"damping_n_s_per_m": d.damping_n_s_per_m * value},
        ),
        "air_compliance_fraction": lambda: BASE.replace(fluid={"air_compliance_fraction": value}),
        "coercive_field_scale": lambda: BASE.replace(
            hysteresis={"coercive_field_v_per_m": h.coercive_field_v_per_m * value}
        ),
    }[name]()


CASES = [
    ("oil_volume_scale", 1.2),
    ("ogden_modulus_scale", 1.15),
    ("damping_scale", 3.0),
    ("air_compliance_fraction", 0.9),
    ("coercive_field_scale", 0.8),
]


@pytest.mark.parametrize("backend", [pytest.param("numpy", marks=pytest.mark.slow), "numba"])
@pytest.mark.parametrize("name, value", CASES)
def test_varied_row_equals_a_separately_built_parameter_set(name, value, backend):
    if backend == "numba":
        pytest.importorskip("numba")
    plant = Plant(BASE)
    # row 1 varied, rows 0 and 2 nominal: the batch mixes devices
    op = plant.operating_point(
        AMB, n=3, variation={name: np.array([plant.nominal_values()[name], value, plant.nominal_values()[name]])}
    )
    xs, _ = _run(plant, op, backend)
    ref_plant = Plant(_scaled_params(name, value))
    ref_op = ref_plant.operating_point(AMB[1:2], n=1)
    np.testing.assert_allclose(op.x2_rest_m[1], ref_op.x2_rest_m[0], rtol=1e-12, atol=1e-18)
    ref, _ = _run(ref_plant, ref_op, backend)
    assert _close(ref[:, 0], xs[:, 1], 0) < 1e-9
    nom_plant = Plant(BASE)
    nom, _ = _run(nom_plant, nom_plant.operating_point(AMB[[0, 2]], n=2), backend)
    # nominal rows of a varied batch: the unvaried core (to rounding: NumPy's SIMD loops
    # round a row differently by its position in the batch)
    assert _close(nom, xs[:, [0, 2]], 0) < 1e-12
    # the variation made a difference that the comparison resolves
    nom1, _ = _run(nom_plant, nom_plant.operating_point(AMB[1:2], n=1), backend)
    assert _close(nom1[:, 0], xs[:, 1], 0) > 1e-5


def test_nominal_variation_is_the_unvaried_core_bit_for_bit():
    plant = Plant(BASE)
    op0 = plant.operating_point(AMB, n=3)
    explicit = {k: np.full(3, v) for k, v in plant.nominal_values().items()}
    op1 = plant.operating_point(AMB, n=3, variation=explicit)
    assert op1.variation.is_nominal_for(plant.nominal_variation(3))
    np.testing.assert_array_equal(op0.x2_rest_m, op1.x2_rest_m)
    a, _ = _run(plant, op0, "numpy", 60)
    b, _ = _run(plant, op1, "numpy", 60)
    np.testing.assert_array_equal(a, b)
    # and rhs_jac of the nominal variation equals the plant constants' formulas
    x = plant.rest_state(op0) + np.array([1e-6, 1e-3, 1e4, 2e4, 1e-5, 1e-2])
    f, J = rhs_jac(plant, op1, x, np.full(3, 5.0))
    np.testing.assert_array_equal(J[:, 1, 1], -plant.c_p / plant.m_p)
    np.testing.assert_array_equal(J[:, 5, 5], -plant.c_r / plant.m_r)
    np.testing.assert_array_equal(f, rhs_jac(plant, op0, x, np.full(3, 5.0))[0])


def test_numba_matches_numpy_on_random_variations():
    pytest.importorskip("numba")
    rng = np.random.default_rng(7)
    for stack in ("linear", "ferroelectric"):
        for kin, bias in (("clamped_cavity", 406e3), ("free_sphere", 200e3)):
            plant = Plant(
                BASE.replace(
                    stack={"model": stack}, diaphragm={"kinematics": kin}, operating={"bias_pressure_pa": bias}
                )
            )
            n = 4
            var = {
                "air_compliance_fraction": rng.uniform(0.0, 1.0, n),
                "oil_volume_scale": rng.uniform(0.7, 1.4, n),
                "ogden_modulus_scale": rng.uniform(1.0, 1.3, n),
                "coercive_field_scale": rng.uniform(0.7, 1.3, n),
                "damping_scale": rng.uniform(0.3, 3.0, n),
            }
            op = plant.operating_point(rng.uniform(0, 690e3, n), n=n, variation=var)
            a, sa = _run(plant, op, "numpy", 80, substeps=2)
            b, sb = _run(plant, op, "numba", 80, substeps=2)
            assert _close(a, b, 0) < 1e-9
            if stack == "ferroelectric":
                np.testing.assert_allclose(sa.hysterons, sb.hysterons, rtol=1e-12)
                np.testing.assert_allclose(sa.force_n, sb.force_n, rtol=1e-9)
            assert np.ptp(a[-1, :, 4] - op.x2_rest_m) > 1e-6  # rows differ


def test_poled_state_and_rest_polarization_use_the_scaled_coercive_field():
    plant = Plant(BASE)
    op = plant.operating_point(0.0, n=2, variation={"coercive_field_scale": np.array([1.0, 1.5])})
    s = initial_state(plant, op)
    np.testing.assert_array_equal(s.hysterons[0], -plant.hem.coercive)
    np.testing.assert_allclose(s.hysterons[1], -1.5 * plant.hem.coercive, rtol=1e-15)
    p0 = plant.stack_rest_polarization(op)
    assert p0[0] == plant.hem_p0
    ref = Plant(_scaled_params("coercive_field_scale", 1.5))
    assert p0[1] == pytest.approx(ref.hem_p0, rel=1e-12)
    assert p0[1] != p0[0]


@pytest.mark.parametrize("name", list(VARIED))
def test_out_of_range_values_are_refused_by_name(name):
    plant = Plant(BASE)
    bad = VARIED[name].high * 2.0 + 1.0
    with pytest.raises(ValueError, match=name):
        plant.operating_point(0.0, n=2, variation={name: bad})
    with pytest.raises(ValueError, match=name):
        plant.operating_point(0.0, n=2, variation={name: np.ones(3)})  # wrong shape


def test_bad_variation_inputs_are_refused():
    plant = Plant(BASE)
    with pytest.raises(ValueError, match="unknown randomizable parameter 'oil_scale'"):
        plant.operating_point(0.0, n=2, variation={"oil_scale": 1.0})
    with pytest.raises(ValueError, match="variation has 3 rows"):
        plant.operating_point(0.0, n=2, variation=plant.nominal_variation(3))
    with pytest.raises(ValueError, match="variation must be a Variation"):
        plant.operating_point(0.0, n=2, variation=[1.0, 2.0])
    with pytest.raises(ValueError, match="damping_scale"):
        plant.operating_point(0.0, n=1, variation={"damping_scale": np.nan})


def test_a_membrane_too_soft_for_the_bias_is_refused_naming_ogden_modulus_scale():
    # the free sphere snaps through near 420 kPa: at 200 kPa bias a 0.3x membrane cannot hold it
    plant = Plant(BASE.replace(diaphragm={"kinematics": "free_sphere"}, operating={"bias_pressure_pa": 200e3}))
    assert plant.operating_point(0.0, n=1, variation={"ogden_modulus_scale": 0.6}).x2_rest_m[0] > 0
    with pytest.raises(ValueError, match="ogden_modulus_scale"):
        plant.operating_point(0.0, n=2, variation={"ogden_modulus_scale": np.array([1.0, 0.3])})


def test_operating_point_rows_take_and_repeat():
    plant = Plant(BASE)
    op = plant.operating_point(AMB, n=3, variation={"damping_scale": np.array([1.0, 2.0, 3.0])})
    r = op.repeat(2)
    np.testing.assert_array_equal(r.variation.damping_scale, [1, 1, 2, 2, 3, 3])
    np.testing.assert_array_equal(r.x2_rest_m, np.repeat(op.x2_rest_m, 2))
    t = op.repeat(2, tile=True)
    np.testing.assert_array_equal(t.ambient_pa, np.tile(AMB, 2))
    assert isinstance(op.take([2]).variation, Variation) and op.take([2]).n == 1
    with pytest.raises(ValueError, match="variation must be a Variation of 3 rows"):
        type(op)(op.ambient_pa, op.rest_pa, op.x2_rest_m, op.variation.take([0]))
