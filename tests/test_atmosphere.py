"""US Standard Atmosphere 1976 against its published tables; hypsometric heights."""

from __future__ import annotations

import numpy as np
import pytest

from inswind.models import atmosphere as atm

# [USSA76] Table 4: layer bases in geopotential metres, molecular-scale temperature, pressure.
TABLE4 = [
    (0.0, 288.15, 101325.0),
    (11000.0, 216.65, 22632.06),
    (20000.0, 216.65, 5474.889),
    (32000.0, 228.65, 868.0187),
    (47000.0, 270.65, 110.9063),
    (51000.0, 270.65, 66.93887),
    (71000.0, 214.65, 3.956420),
]

# [USSA76] Table I (geometric altitude): Z (m), T (K), P (Pa), rho (kg/m^3), 5 digits.
TABLE1_GEOMETRIC = [
    (5000.0, 255.676, 5.4048e4, 7.3643e-1),
    (11000.0, 216.774, 2.2700e4, 3.6480e-1),
    (20000.0, 216.650, 5.5293e3, 8.8910e-2),
    (30000.0, 226.509, 1.1970e3, 1.8410e-2),
]


def test_constants() -> None:
    assert atm.R_AIR == pytest.approx(287.0531, abs=1e-4)
    assert atm.R_AIR == atm.R_STAR / atm.M0


@pytest.mark.parametrize(("h", "t", "p"), TABLE4)
def test_table4_layer_bases(h: float, t: float, p: float) -> None:
    assert atm.temperature_k(h) == pytest.approx(t, abs=1e-9)
    assert atm.pressure_pa(h) == pytest.approx(p, rel=1e-6)
    # Continuity from below at each base.
    assert atm.pressure_pa(h - 1e-6) == pytest.approx(atm.pressure_pa(h), rel=1e-9)
    assert atm.temperature_k(h - 1e-6) == pytest.approx(t, abs=1e-7)


def test_five_km_geopotential_versus_geometric() -> None:
    # 5 km geopotential: T = 255.65 K, P = 54019.9 Pa; 5 km geometric (H = 4996.07 m'):
    # T = 255.676 K, P = 54048.3 Pa (Table I).
    assert atm.temperature_k(5000.0) == pytest.approx(255.65, abs=1e-9)
    assert atm.pressure_pa(5000.0) == pytest.approx(54019.9, abs=0.05)
    h = atm.geometric_to_geopotential(5000.0)
    assert h == pytest.approx(4996.07, abs=0.01)
    assert atm.pressure_pa(h) == pytest.approx(54048.3, abs=0.05)


@pytest.mark.parametrize(("z", "t", "p", "rho"), TABLE1_GEOMETRIC)
def test_table1_geometric(z: float, t: float, p: float, rho: float) -> None:
    h = atm.geometric_to_geopotential(z)
    assert atm.temperature_k(h) == pytest.approx(t, abs=6e-4)
    assert atm.pressure_pa(h) == pytest.approx(p, rel=6e-5)
    assert atm.density_kgm3(h) == pytest.approx(rho, rel=6e-5)


def test_86km_top() -> None:
    # Table I at 86 km geometric: P = 3.7338e-1 Pa; T_M = 186.946 K (kinetic 186.87 K).
    h = atm.geometric_to_geopotential(86000.0)
    assert h == pytest.approx(84852.0, abs=0.5)
    assert atm.pressure_pa(h) == pytest.approx(0.37338, rel=1e-4)
    assert atm.temperature_k(h) == pytest.approx(186.946, abs=2e-3)


def test_geometric_geopotential_round_trip() -> None:
    z = np.linspace(-2000.0, 90000.0, 1001)
    np.testing.assert_allclose(atm.geopotential_to_geometric(atm.geometric_to_geopotential(z)), z,
                               atol=1e-8)


def test_inverse_pressure_round_trip_all_layers() -> None:
    h = np.linspace(-500.0, 84852.0, 20001)
    np.testing.assert_allclose(atm.geopotential_from_pressure(atm.pressure_pa(h)), h, atol=1e-6)
    with pytest.raises(ValueError):
        atm.geopotential_from_pressure([1000.0, 0.0])


def test_inverse_is_not_troposphere_only() -> None:
    # A troposphere-only formula (as in gtsam 4.3 BarometricFactor) gives 18919 m at
    # 5474.8 Pa and 25319 m at 1197 Pa. The standard gives 20000 m' and 30000 m geometric.
    assert atm.geopotential_from_pressure(5474.889) == pytest.approx(20000.0, abs=0.01)
    assert atm.geopotential_from_pressure(22632.06) == pytest.approx(11000.0, abs=0.01)
    z30 = atm.geopotential_to_geometric(atm.geopotential_from_pressure(1197.0))
    assert z30 == pytest.approx(30000.0, abs=0.5)  # 1197.0 is rounded to 0.05 Pa ~ 0.3 m


def test_hypsometric_thickness_isothermal_closed_form() -> None:
    # Isothermal layer: thickness = R T/g ln(p1/p2) exactly; 216.65 K, 22632 -> 5474.9 Pa
    # is the standard's 11-20 km isothermal layer: 9000 m'.
    dz = atm.hypsometric_thickness_m(22632.06, 5474.889, 216.65)
    assert dz == pytest.approx(9000.0, abs=0.01)
    assert atm.hypsometric_thickness_m(5474.889, 22632.06, 216.65) == pytest.approx(-9000.0,
                                                                                    abs=0.01)


def test_hypsometric_heights_from_standard_samples_every_10m() -> None:
    h_true = np.arange(0.0, 32000.0 + 1e-9, 10.0)
    p = atm.pressure_pa(h_true)
    t = atm.temperature_k(h_true)
    z = atm.hypsometric_heights(p[1:], t[1:], p[0], 0.0, temp0_k=t[0])
    err = z - h_true[1:]
    assert np.max(np.abs(err)) < 1e-3  # mean-temperature rule, 10 m steps
    i30 = np.searchsorted(h_true, 30000.0) - 1
    assert abs(err[i30]) < 1.0
    # Missing temperatures fall back to the standard atmosphere: same profile.
    z_none = atm.hypsometric_heights(p[1:], None, p[0], 0.0)
    assert np.max(np.abs(z_none - h_true[1:])) < 1e-3


def test_hypsometric_coarse_steps_still_close() -> None:
    # 1 km steps through the 32 km: for a linear T profile the mean-of-ends rule
    # overestimates each step by ~ dz (dT/T)^2 / 12 (~0.05 m per km in the troposphere).
    h_true = np.arange(0.0, 32001.0, 1000.0)
    z = atm.hypsometric_heights(atm.pressure_pa(h_true[1:]), atm.temperature_k(h_true[1:]),
                                atm.pressure_pa(0.0), 0.0, temp0_k=288.15)
    err = z - h_true[1:]
    assert np.all(err > 0.0) and np.max(err) < 1.0
    assert err[0] == pytest.approx(1000.0 * (6.5 / 284.9) ** 2 / 12.0, rel=0.1)


def test_streaming_equals_vectorised_with_descent_and_gaps() -> None:
    rng = np.random.default_rng(11)
    h = np.concatenate([np.linspace(100, 25000, 400), np.linspace(25000, 10000, 100)])
    p = atm.pressure_pa(h) * (1 + 1e-4 * rng.standard_normal(h.size))
    t = atm.temperature_k(h) + rng.normal(0.0, 2.0, h.size)
    t[::7] = np.nan
    p0, t0 = float(atm.pressure_pa(100.0)), 290.0
    z_vec = atm.hypsometric_heights(p, t, p0, 100.0, temp0_k=t0)
    hh = atm.HypsometricHeight(p0, 100.0, t0)
    z_str = np.array([hh.update(pk, None if np.isnan(tk) else tk)
                      for pk, tk in zip(p, t, strict=True)])
    np.testing.assert_allclose(z_vec, z_str, rtol=0, atol=1e-9)
    assert hh.z_geop_m == z_str[-1]
    # The descent brings the height back down near 10 km (T noise, p noise ~ few m).
    assert z_str[-1] == pytest.approx(10000.0, abs=30.0)
    assert z_str[399] > z_str[-1]


def test_streaming_rejects_bad_pressure_and_equal_pressure_adds_nothing() -> None:
    hh = atm.HypsometricHeight(100000.0, 50.0)
    assert hh.update(100000.0, 280.0) == pytest.approx(50.0)
    with pytest.raises(ValueError):
        hh.update(-1.0, 280.0)
    with pytest.raises(ValueError):
        atm.HypsometricHeight(0.0, 0.0)
