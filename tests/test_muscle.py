"""Tests of the static McKibben model (thesis Eq. 4.1-4.15, SPEC section 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_muscle import muscle as mu
from mpc_muscle.muscle import MuscleGeometry

REF = MuscleGeometry()  # Table 6.2: L0 = 540 mm, b = 594 mm, D0 = 17 mm, n = 5.4
THICK = MuscleGeometry(t_k=1.0)
L_GRID = np.linspace(350.0, 590.0, 25)
P_GRID = np.array([0.05, 0.1, 0.15, 0.2, 0.25, 0.3])


def test_reference_geometry_defaults() -> None:
    assert (REF.L0, REF.b, REF.D0, REF.n, REF.t_k) == (540.0, 594.0, 17.0, 5.4, 0.0)


def test_zero_force_angle_eq_4_9() -> None:
    # Eq. 4.9: psi_max = arccos(1/sqrt(3)) = 54.7356 deg
    assert math.degrees(mu.PSI_MAX) == pytest.approx(54.7356, abs=1e-4)
    psi = math.radians(54.7356103172)
    assert mu.ideal_force_from_angle(psi, 0.3, REF) == pytest.approx(0.0, abs=1e-8)
    assert mu.ideal_force(REF.b / math.sqrt(3.0), 0.3, REF) == pytest.approx(0.0, abs=1e-9)
    # positive below psi_max (longer muscle), negative above
    assert mu.ideal_force_from_angle(psi - 0.01, 0.3, REF) > 0.0
    assert mu.ideal_force_from_angle(psi + 0.01, 0.3, REF) < 0.0


def test_force_from_angle_equals_force_from_length() -> None:
    psi = np.asarray(mu.angle_from_length(L_GRID, REF))
    np.testing.assert_allclose(mu.ideal_force_from_angle(psi[:, None], P_GRID, REF),
                               mu.ideal_force(L_GRID[:, None], P_GRID, REF), rtol=1e-12,
                               atol=1e-10)


@pytest.mark.parametrize("psi0", [None, 0.3, 0.6, 1.2])
def test_ideal_force_equals_tondu_lopez(psi0: float | None) -> None:
    # SPEC section 3: Tondu-Lopez form is identical to Eq. 4.8 for the ideal cylinder
    F48 = np.asarray(mu.ideal_force(L_GRID[:, None], P_GRID, REF))
    Ftl = np.asarray(mu.tondu_lopez_force(L_GRID[:, None], P_GRID, REF, psi0=psi0))
    assert F48.shape == (L_GRID.size, P_GRID.size)
    np.testing.assert_allclose(Ftl, F48, rtol=1e-12, atol=1e-9)


def test_reference_forces_table_6_2() -> None:
    # Brief / SPEC reference numbers: Table 6.2 muscle at 0.25 MPa: 356.1 N at L = 540 mm and
    # 95.0 N at L = 405 mm (Eq. 4.8: p (3 L^2 - b^2) / (4 pi n^2) = 356.109 N and 94.996 N)
    assert mu.ideal_force(540.0, 0.25, REF) == pytest.approx(356.1, abs=0.1)
    assert mu.ideal_force(405.0, 0.25, REF) == pytest.approx(95.0, abs=0.1)
    assert mu.thick_wall_force(540.0, 0.25, REF) == pytest.approx(356.1, abs=0.1)


def test_thick_wall_with_zero_thickness_is_eq_4_8() -> None:
    np.testing.assert_allclose(mu.thick_wall_force(L_GRID[:, None], P_GRID, REF),
                               mu.ideal_force(L_GRID[:, None], P_GRID, REF), rtol=1e-12,
                               atol=1e-9)


@pytest.mark.parametrize("t_k", [0.5, 1.0, 2.0])
def test_thick_wall_force_matches_finite_difference(t_k: float) -> None:
    # definition Eq. 4.11: F = -p dV/dL with V of Eq. 4.12 (central difference, h = 1e-3 mm)
    g = MuscleGeometry(t_k=t_k)
    L = np.linspace(360.0, 560.0, 21)
    h = 1e-3
    dV = (np.asarray(mu.thick_wall_volume(L + h, g)) - np.asarray(mu.thick_wall_volume(L - h, g)))
    for p in P_GRID:
        np.testing.assert_allclose(mu.thick_wall_force(L, p, g), -p * dV / (2 * h), rtol=1e-6)


def test_thick_wall_closed_form_equals_casadi_and_corrected_eq_4_15() -> None:
    f = mu.thick_wall_force_function(THICK)
    L = np.linspace(360.0, 560.0, 11)
    F = np.asarray(mu.thick_wall_force(L, 0.2, THICK))
    Fca = np.array([float(f(x, 0.2)) for x in L])
    np.testing.assert_allclose(F, Fca, rtol=1e-12)
    # Eq. 4.15 with the factor corrected (2 sin psi, not the printed 2 sin^2 psi)
    psi = np.arccos(L / THICK.b)
    k = THICK.b / (math.pi * THICK.n)
    t = THICK.t_k
    F415 = (math.pi * 0.2 / 4 * k**2 * (3 * np.cos(psi) ** 2 - 1)
            + math.pi * 0.2 * t * (k * (2 * np.sin(psi) - 1 / np.sin(psi)) - t))
    np.testing.assert_allclose(F, F415, rtol=1e-12)


def test_thick_wall_force_is_smaller_and_monotone() -> None:
    L = np.linspace(mu.zero_force_length(THICK) + 1e-6, THICK.L0, 200)
    F = np.asarray(mu.thick_wall_force(L, 0.25, THICK))
    assert np.all(np.diff(F) > 0)
    assert mu.thick_wall_force(THICK.L0, 0.25, THICK) < mu.ideal_force(THICK.L0, 0.25, THICK)
    assert mu.thick_wall_force(mu.zero_force_length(THICK), 0.25, THICK) == pytest.approx(
        0.0, abs=1e-9)


def test_zero_force_length_ideal() -> None:
    assert mu.zero_force_length(REF) == pytest.approx(594.0 / math.sqrt(3.0), rel=1e-14)


def test_volume_at_L0() -> None:
    # SPEC section 7: geometric V(L0) = 90.2 mL (not pi 17^2 540 / 4 = 122.6 mL)
    assert mu.volume_ml(540.0, REF) == pytest.approx(90.2, abs=0.05)
    assert mu.volume(540.0, REF) == pytest.approx(1000 * mu.volume_ml(540.0, REF), rel=1e-15)
    D = mu.diameter_from_length(540.0, REF)
    assert mu.volume(540.0, REF) == pytest.approx(math.pi * 540.0 * D**2 / 4, rel=1e-12)
    assert REF.D_geometric0 == pytest.approx(14.587, abs=1e-3)


def test_dvolume_dlength_analytic_and_sign() -> None:
    h = 1e-3
    fd = (np.asarray(mu.volume(L_GRID + h, REF)) - np.asarray(mu.volume(L_GRID - h, REF))) / (2 * h)
    np.testing.assert_allclose(mu.dvolume_dlength(L_GRID, REF), fd, rtol=1e-7)
    # monotone branch b/sqrt(3) < L <= b: dV/dL < 0
    assert np.all(np.asarray(mu.dvolume_dlength(L_GRID, REF)) < 0)
    assert mu.dvolume_dlength(300.0, REF) > 0


@pytest.mark.parametrize("geom", [REF, THICK], ids=["ideal", "t_k=1mm"])
def test_scalar_fast_form_is_the_array_definition(geom: MuscleGeometry) -> None:
    # one V(L): volume_and_area (the rig's scalar form) equals Eq. 4.12 and its derivative
    for L in (345.0, 360.0, 450.0, 540.0, 550.0, 590.0):
        V, S = mu.volume_and_area(L, geom)
        assert V == pytest.approx(float(mu.thick_wall_volume(L, geom)), rel=1e-12)
        assert S == pytest.approx(-float(mu.thick_wall_dvolume_dlength(L, geom)), rel=1e-12)
    if geom.t_k == 0.0:  # and Eq. 4.4 for the ideal cylinder
        np.testing.assert_allclose(mu.thick_wall_volume(L_GRID, geom), mu.volume(L_GRID, geom),
                                   rtol=1e-15)
        np.testing.assert_allclose(mu.thick_wall_dvolume_dlength(L_GRID, geom),
                                   mu.dvolume_dlength(L_GRID, geom), rtol=1e-15)


@pytest.mark.parametrize("geom", [REF, THICK], ids=["ideal", "t_k=1mm"])
def test_length_from_volume_inverts_the_volume(geom: MuscleGeometry) -> None:
    L = np.linspace(mu.zero_force_length(geom) + 0.5, 580.0, 41)
    L2, flag = mu.length_from_volume_ml(np.asarray(mu.thick_wall_volume(L, geom)) / 1000.0, geom)
    np.testing.assert_allclose(L2, L, atol=1e-8)
    assert not np.any(flag)


def test_package_keeps_the_public_names() -> None:
    # muscle.py became the package mpc_muscle.muscle; every former name is still importable
    from mpc_muscle.muscle import equilibrium, forces, geometry, volumes  # noqa: F401
    old = ["G", "PSI_MAX", "MuscleGeometry", "REFERENCE_GEOMETRY", "angle_from_diameter",
           "angle_from_length", "contraction_rate", "diameter_from_angle", "diameter_from_length",
           "dvolume_dlength", "equilibrium_contraction_rate", "equilibrium_length",
           "holding_pressure", "ideal_force", "ideal_force_from_angle", "length_from_angle",
           "length_from_contraction_rate", "thick_wall_dvolume_dlength", "thick_wall_force",
           "thick_wall_force_function", "thick_wall_volume", "tondu_lopez_force", "volume",
           "volume_ml", "zero_force_length"]
    assert set(old) <= set(mu.__all__)
    assert all(hasattr(mu, name) for name in mu.__all__)


def test_round_trips() -> None:
    psi = np.asarray(mu.angle_from_length(L_GRID, REF))
    np.testing.assert_allclose(mu.length_from_angle(psi, REF), L_GRID, rtol=1e-13)
    D = np.asarray(mu.diameter_from_angle(psi, REF))
    np.testing.assert_allclose(mu.angle_from_diameter(D, REF), psi, rtol=1e-10)
    np.testing.assert_allclose(D, mu.diameter_from_length(L_GRID, REF), rtol=1e-12)
    eta = np.asarray(mu.contraction_rate(L_GRID, REF))
    np.testing.assert_allclose(mu.length_from_contraction_rate(eta, REF), L_GRID, rtol=1e-13)
    assert mu.contraction_rate(405.0, REF) == pytest.approx(0.25)
    assert isinstance(mu.length_from_angle(0.5, REF), float)


@pytest.mark.parametrize("geom", [REF, THICK], ids=["ideal", "t_k=1mm"])
def test_equilibrium_satisfies_force_balance_and_load_ordering(geom: MuscleGeometry) -> None:
    p = np.arange(0.05, 0.301, 0.05)
    loads = np.array([0.0, 2.0, 5.0, 10.0])
    L = np.asarray(mu.equilibrium_length(p[:, None], loads, geom))
    assert L.shape == (p.size, loads.size)
    for i, pi in enumerate(p):
        for j, m in enumerate(loads):
            if L[i, j] < geom.L0:
                assert mu.thick_wall_force(L[i, j], pi, geom) == pytest.approx(
                    m * mu.G, rel=1e-9, abs=1e-9)
    eta = np.asarray(mu.equilibrium_contraction_rate(p[:, None], loads, geom))
    # more load -> less contraction at every pressure (Fig. 4.2 vs 4.3)
    assert np.all(np.diff(eta, axis=1) < 0)
    # more pressure -> more contraction at every load m > 0; with no load the muscle always
    # contracts to the zero-force length, whatever the pressure
    assert np.all(np.diff(eta[:, 1:], axis=0) > 0)
    np.testing.assert_allclose(eta[:, 0], 1 - mu.zero_force_length(geom) / geom.L0, rtol=1e-12)
    # 10 kg at 0.05 MPa exceeds the force at L0 (clipped: eta = 0)
    assert eta[0, -1] == 0.0


def test_equilibrium_closed_form_ideal() -> None:
    # t_k = 0: p (3 L^2 - b^2) / (4 pi n^2) = m g  ->  L = sqrt((b^2 + 4 pi n^2 m g / p) / 3)
    p, m = 0.2, 10.0
    L_ref = math.sqrt((594.0**2 + 4 * math.pi * 5.4**2 * m * mu.G / p) / 3)
    assert mu.equilibrium_length(p, m, REF) == pytest.approx(L_ref, rel=1e-12)
    assert mu.holding_pressure(m, L_ref, REF) == pytest.approx(p, rel=1e-12)


def test_equilibrium_edge_cases() -> None:
    assert mu.equilibrium_length(0.0, 5.0, REF) == REF.L0
    assert mu.equilibrium_length(0.0, 0.0, REF) == REF.L0
    assert mu.equilibrium_length(0.2, 0.0, REF) == pytest.approx(REF.L_min)
    # 356.1 N at L0 and 0.25 MPa < 50 kg * 9.81 N/kg: clipped at L0 or raise
    assert mu.equilibrium_contraction_rate(0.25, 50.0, REF) == 0.0
    with pytest.raises(ValueError, match="stretch the muscle beyond L0"):
        mu.equilibrium_length(0.25, 50.0, REF, on_overload="raise")


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: MuscleGeometry(L0=300.0), "L0 must be"),
        (lambda: MuscleGeometry(L0=600.0), "L0 must be"),
        (lambda: MuscleGeometry(b=-1.0), "b must be"),
        (lambda: MuscleGeometry(n=0.0), "n must be"),
        (lambda: MuscleGeometry(D0=float("nan")), "D0 must be"),
        (lambda: MuscleGeometry(t_k=-0.1), "t_k must be"),
        (lambda: MuscleGeometry(t_k=8.0), r"t_k must be .*\[mm\]"),
        (lambda: mu.volume(600.0, REF), r"L must be .*\[mm\]"),
        (lambda: mu.angle_from_length(-1.0, REF), "L must be"),
        (lambda: mu.angle_from_diameter(40.0, REF), r"D must be .*\[mm\]"),
        (lambda: mu.length_from_angle(2.0, REF), r"psi must be .*\[rad\]"),
        (lambda: mu.ideal_force(500.0, -0.1, REF), r"p must be .*\[MPa\]"),
        (lambda: mu.ideal_force(500.0, "x", REF), "p must be a real number"),
        (lambda: mu.thick_wall_force(594.0, 0.1, REF), "L must be < b"),
        (lambda: mu.equilibrium_length(0.2, -1.0, REF), r"m must be .*\[kg\]"),
        (lambda: mu.equilibrium_length(0.2, 1.0, REF, on_overload="x"), "on_overload"),
        (lambda: mu.holding_pressure(5.0, 300.0, REF), "L must be in"),
        (lambda: mu.tondu_lopez_force(500.0, 0.1, REF, psi0=0.0), "psi0 must be"),
        (lambda: mu.volume(500.0, geometry="ref"), "geometry must be"),
    ],
)
def test_bad_input_raises(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()
