"""Tests of scatterkit.polarization: bases, RCSD algebra, Fresnel, Church Q, far-field H.

Oracles #4, #5 and #18 of the physics reference (Sec. 8), and a comparison with NIST SCATMECH.
"""

from __future__ import annotations

import numpy as np
import pytest

from scatterkit.errors import ScatterkitValueError
from scatterkit.polarization import (
    apply_jones,
    basis_change,
    church_q,
    coherency_matrix,
    degree_of_polarization,
    direction,
    far_field_h,
    far_field_h_vectors,
    fresnel_coefficients,
    fresnel_reflectance,
    h_obliquity,
    intensity,
    natural_light,
    obliquity_c,
    q_bar,
    rotation_matrix,
    sp_basis,
)

AL = (0.958 + 6.69j) ** 2
GLASS = 1.5**2
EPS_SET = [GLASS, AL, (0.18 + 3.0j) ** 2, (4.05 + 0.05j) ** 2]  # glass, Al, Au-like, Si


# -- bases --------------------------------------------------------------------------------------
def test_sp_basis_is_right_handed_and_orthonormal_for_random_directions():
    rng = np.random.default_rng(0)
    k = rng.normal(size=(4, 5, 3))
    s, p = sp_basis(k)
    kh = k / np.linalg.norm(k, axis=-1, keepdims=True)
    np.testing.assert_allclose(np.einsum("...i,...i", s, s), 1, atol=1e-14)
    np.testing.assert_allclose(np.einsum("...i,...i", s, kh), 0, atol=1e-14)
    np.testing.assert_allclose(np.cross(s, p), kh, atol=1e-14)
    assert np.allclose(s[..., 2], 0)  # s lies in the mean plane


def test_sp_basis_along_the_normal_uses_v_hat():
    v = np.array([-np.sin(0.4), np.cos(0.4), 0.0])
    s, p = sp_basis([0.0, 0.0, 1.0], v_hat=v)
    np.testing.assert_allclose(s, v)
    np.testing.assert_allclose(p, np.cross([0, 0, 1.0], v))
    with pytest.raises(ScatterkitValueError):
        sp_basis([0.0, 0.0, 0.0])


def test_s_is_shared_by_incident_and_reflected_waves_in_the_plane_of_incidence():
    k_in = -direction(0.7, np.pi)  # source at azimuth pi: u = +x
    k_out = direction(0.7, 0.0)
    np.testing.assert_allclose(sp_basis(k_in)[0], sp_basis(k_out)[0], atol=1e-15)


def test_basis_change_and_rotation_preserve_intensity():
    k = direction(0.3, 0.2)
    s1, p1 = sp_basis(k)
    r = rotation_matrix(0.6)
    s2 = np.cos(0.6) * s1 + np.sin(0.6) * p1
    p2 = -np.sin(0.6) * s1 + np.cos(0.6) * p1
    np.testing.assert_allclose(basis_change(s1, p1, s2, p2), r, atol=1e-15)
    jones = np.array([1.0 + 0.5j, -0.2j])
    lm = coherency_matrix(jones)
    np.testing.assert_allclose(intensity(apply_jones(r, lm)), intensity(lm))
    assert rotation_matrix(np.zeros((3, 2))).shape == (3, 2, 2, 2)


# -- RCSD ---------------------------------------------------------------------------------------
def test_natural_light_is_half_identity_with_trace_equal_to_intensity():
    lm = natural_light(np.array([[1.0, 2.0], [3.0, np.nan]]))
    assert lm.shape == (2, 2, 2, 2)
    np.testing.assert_allclose(lm[0, 1], np.eye(2))
    np.testing.assert_allclose(intensity(lm)[:1], [[1.0, 2.0]])
    assert np.isnan(intensity(lm)[1, 1])
    np.testing.assert_allclose(degree_of_polarization(lm[0]), 0.0, atol=1e-15)
    # invariant under basis rotation
    r = rotation_matrix(1.1)
    np.testing.assert_allclose(apply_jones(r, lm[0, 0]), lm[0, 0], atol=1e-15)


def test_coherency_matrix_of_a_pure_state_is_fully_polarised():
    e = np.array([[1.0, 1j], [2.0, 0.0]]) / np.sqrt([[2.0], [4.0]])
    lm = coherency_matrix(e)
    np.testing.assert_allclose(intensity(lm), [1.0, 1.0])
    np.testing.assert_allclose(degree_of_polarization(lm), 1.0, atol=1e-7)
    np.testing.assert_allclose(lm, np.conj(np.swapaxes(lm, -1, -2)))
    with pytest.raises(ScatterkitValueError):
        coherency_matrix(np.ones(3))


def test_apply_jones_broadcasts_over_leading_axes():
    a = np.broadcast_to(np.diag([0.5, -0.25j]), (4, 3, 2, 2))
    out = apply_jones(a, natural_light(np.ones(3)))
    assert out.shape == (4, 3, 2, 2)
    np.testing.assert_allclose(intensity(out), 0.5 * (0.25 + 0.0625))


# -- oracle #4: Fresnel -----------------------------------------------------------------------
def test_fresnel_glass_at_45_degrees():
    rs, rp = fresnel_coefficients(np.pi / 4, GLASS)
    assert rs == pytest.approx(-0.303337, abs=5e-7)
    assert rp == pytest.approx(0.092013, abs=5e-7)


def test_fresnel_aluminium_at_45_degrees():
    rs, rp = fresnel_coefficients(np.pi / 4, AL)
    assert rs == pytest.approx(-0.951096 - 0.198176j, abs=5e-7)
    assert rp == pytest.approx(0.865310 + 0.376969j, abs=5e-7)


def test_fresnel_reflectance_of_aluminium_at_40_degrees():
    assert fresnel_reflectance(np.radians(40), AL) == pytest.approx(0.918879, abs=5e-7)


def test_fresnel_normal_incidence_and_pec_limits():
    rs, rp = fresnel_coefficients(0.0, GLASS)
    assert rp == pytest.approx(0.2) and rs == pytest.approx(-0.2)
    rs, rp = fresnel_coefficients(np.radians(37.0), -1e12 + 1e12j)
    assert rs == pytest.approx(-1, abs=1e-5) and rp == pytest.approx(1, abs=1e-5)


def test_fresnel_broadcasts_and_propagates_nan():
    th = np.linspace(0, np.pi / 2, 5)[:, None]
    rs, rp = fresnel_coefficients(th, np.array(EPS_SET)[None, :])
    assert rs.shape == rp.shape == (5, 4)
    np.testing.assert_allclose(np.abs(rs[-1]), 1.0)  # grazing: |r| = 1
    r = fresnel_reflectance(np.array([np.nan, 0.1]), GLASS)
    assert np.isnan(r[0]) and np.isfinite(r[1])


def test_fresnel_rejects_gain_media_and_bad_angles():
    with pytest.raises(ScatterkitValueError, match="Im"):
        fresnel_coefficients(0.3, 2.0 - 0.1j)
    with pytest.raises(ScatterkitValueError):
        fresnel_coefficients(-0.1, GLASS)
    with pytest.raises(ScatterkitValueError):
        fresnel_coefficients(2.0, GLASS)


def test_transmitted_wave_decays_into_the_medium():
    from scatterkit.polarization import fresnel_w

    w = fresnel_w(np.array([AL, 0.5 + 0j, GLASS]), np.radians(60))
    assert np.all(w.imag >= 0)
    assert w[1].imag > 0  # eps < sin^2: evanescent, decaying branch


# -- oracle #18: boundary conditions with these signs -----------------------------------------
@pytest.mark.parametrize("eps", [GLASS, AL, (4.05 + 0.05j) ** 2])
@pytest.mark.parametrize("theta_deg", [5.0, 30.0, 60.0, 85.0])
def test_tangential_e_and_h_are_continuous_with_these_fresnel_signs(eps, theta_deg):
    th, phi_src = np.radians(theta_deg), 2.2  # arbitrary azimuth of the source
    omega = direction(th, phi_src)
    k_i = -omega
    k_r = np.array([k_i[0], k_i[1], -k_i[2]])
    w = np.sqrt(eps - np.sin(th) ** 2 + 0j)
    k_t = np.array([k_i[0], k_i[1], -w])  # (k/k0), medium below z = 0
    s_i, p_i = sp_basis(k_i)
    s_r, p_r = sp_basis(k_r)
    rs, rp = fresnel_coefficients(th, eps)
    z = np.array([0.0, 0.0, 1.0])

    def tangential(v):
        return v - np.dot(v, z) * z

    for pol, r in (("s", rs), ("p", rp)):
        e_in = s_i if pol == "s" else p_i
        e_re = r * (s_r if pol == "s" else p_r)
        h_above = np.cross(k_i, e_in) + np.cross(k_r, e_re)  # H Z0 = k_hat x E in vacuum
        e_above = e_in + e_re
        # transmitted field: s along s_i; p along k_t x s_i; amplitude fixed by tangential E
        shape = s_i if pol == "s" else np.cross(k_t, s_i)
        basis = s_i if pol == "s" else tangential(p_i)
        amp = np.dot(tangential(e_above), basis) / np.dot(tangential(shape), basis)
        e_t = amp * shape
        h_t = np.cross(k_t, e_t)
        np.testing.assert_allclose(tangential(e_t), tangential(e_above), atol=1e-14)
        np.testing.assert_allclose(tangential(h_t), tangential(h_above), atol=1e-13)


def test_boundary_check_fails_with_the_wrong_sign_of_rp():
    th, eps = np.radians(40.0), GLASS
    k_i = -direction(th, np.pi)
    k_r = np.array([k_i[0], k_i[1], -k_i[2]])
    k_t = np.array([k_i[0], k_i[1], -np.sqrt(eps - np.sin(th) ** 2)])
    s_i, p_i = sp_basis(k_i)
    _, p_r = sp_basis(k_r)
    _, rp = fresnel_coefficients(th, eps)
    e_above = p_i - rp * p_r  # deliberately wrong sign
    shape = np.cross(k_t, s_i)
    amp = e_above[0] / shape[0]
    h_above = np.cross(k_i, p_i) + np.cross(k_r, -rp * p_r)
    assert abs(np.cross(k_t, amp * shape)[1] - h_above[1]) > 1e-2


# -- Church Q ----------------------------------------------------------------------------------
@pytest.mark.parametrize("eps", EPS_SET)
def test_church_q_at_specular_is_diag_minus_rs_rp_in_the_literal_convention(eps):
    th = np.radians(np.linspace(0, 89, 90))
    q = church_q(th, th, 0.0, eps, convention="literal")
    rs, rp = fresnel_coefficients(th, eps)
    np.testing.assert_allclose(q[:, 0, 0], -rs, atol=1e-13)
    np.testing.assert_allclose(q[:, 1, 1], rp, atol=1e-13)
    np.testing.assert_allclose(q[:, 0, 1], 0, atol=1e-15)
    np.testing.assert_allclose(q[:, 1, 0], 0, atol=1e-15)


@pytest.mark.parametrize("eps", EPS_SET)
def test_church_q_at_specular_is_the_fresnel_jones_matrix_in_the_covariant_convention(eps):
    th = np.radians(np.linspace(0, 89, 90))
    q = church_q(th, th, 0.0, eps)
    rs, rp = fresnel_coefficients(th, eps)
    np.testing.assert_allclose(q[:, 0, 0], rs, atol=1e-13)
    np.testing.assert_allclose(q[:, 1, 1], rp, atol=1e-13)


@pytest.mark.parametrize("convention", ["covariant", "literal"])
def test_church_q_in_plane_cross_terms_vanish_and_reciprocity_holds(convention):
    rng = np.random.default_rng(3)
    ti, to = rng.uniform(0, 1.5, (2, 200))
    phi = rng.uniform(-np.pi, np.pi, 200)
    for eps in EPS_SET:
        inplane = church_q(ti, to, np.where(phi > 0, 0.0, np.pi), eps, convention=convention)
        np.testing.assert_allclose(inplane[:, 0, 1], 0, atol=1e-15)
        np.testing.assert_allclose(inplane[:, 1, 0], 0, atol=1e-15)
        fwd = church_q(ti, to, phi, eps, convention=convention)
        rev = church_q(to, ti, phi, eps, convention=convention)
        np.testing.assert_allclose(fwd, np.swapaxes(rev, -1, -2), rtol=1e-13, atol=1e-15)


def test_church_q_transforms_covariantly_under_a_rotation_of_the_frame_at_normal_incidence():
    # At theta_i = 0 the incident s/p basis is (v, u) and depends on the chosen u. Rotating u
    # by beta changes phi_o to phi_o - beta and the incident basis by a rotation, so
    # Q(phi) M(beta) = Q(phi - beta) must hold for the physical scattered field.
    beta, phi = 0.7, np.linspace(-3, 3, 13)
    m = np.array([[np.cos(beta), np.sin(beta)], [-np.sin(beta), np.cos(beta)]])
    for eps in EPS_SET:
        q = church_q(0.0, 0.6, phi, eps)
        np.testing.assert_allclose(q @ m, church_q(0.0, 0.6, phi - beta, eps), atol=1e-14)
        lit = church_q(0.0, 0.6, phi, eps, convention="literal")
        assert not np.allclose(lit @ m, church_q(0.0, 0.6, phi - beta, eps, convention="literal"))


def test_q_bar_is_the_same_in_both_conventions_and_independent_of_phi_at_normal_incidence():
    phi = np.linspace(0, 2 * np.pi, 9)
    qa = q_bar(church_q(0.0, 0.5, phi, AL))
    qb = q_bar(church_q(0.0, 0.5, phi, AL, convention="literal"))
    np.testing.assert_allclose(qa, qb, rtol=1e-15)
    np.testing.assert_allclose(qa, qa[0], rtol=1e-13)
    q_spec = q_bar(church_q(0.4, 0.4, 0.0, AL))
    assert q_spec == pytest.approx(float(fresnel_reflectance(0.4, AL)), rel=1e-13)


def test_church_q_broadcasts_nan_and_rejects_bad_input():
    q = church_q(np.zeros((3, 1, 1)), np.linspace(0, 1, 4)[:, None], np.zeros(5), GLASS)
    assert q.shape == (3, 4, 5, 2, 2)
    assert np.all(np.isnan(church_q(np.nan, 0.3, 0.0, GLASS)))
    with pytest.raises(ScatterkitValueError):
        church_q(0.1, 0.2, 0.0, 2.0 - 1j)
    with pytest.raises(ScatterkitValueError):
        church_q(0.1, 0.2, 0.0, GLASS, convention="paper")


# -- independent first-order code: NIST SCATMECH ---------------------------------------------
def _scatmech_jones(nk: complex, lam_um: float, ti: float, to: float, po: float) -> np.ndarray:
    brdf = pytest.importorskip("pySCATMECH.brdf")
    model = brdf.BRDF_Model("Microroughness_BRDF_Model", psd="Gaussian_PSD_Function")
    model.setParameters(
        {"lambda": lam_um, "substrate": f"({nk.real},{nk.imag})", "psd.sigma": 0.001,
         "psd.length": 0.25}
    )
    return np.asarray(model.JonesBRDF(ti, to, po))


@pytest.mark.parametrize("nk", [1.5 + 0j, 0.958 + 6.69j, 0.18 + 3.0j, 4.05 + 0.05j])
@pytest.mark.parametrize("lam_um", [0.45, 0.633])
def test_church_q_matches_scatmech_rayleigh_rice_jones_matrix(nk, lam_um):
    # SCATMECH's Microroughness_BRDF_Model (Rayleigh-Rice) returns the Jones BRDF
    # J = sqrt(16 pi^2 cos_i cos_o PSD(f0) / lambda^4) Q, here up to one overall sign.
    geometries = np.radians([(30, 40, 25), (10, 60, 120), (50, 20, -70), (0, 45, 33),
                             (70, 70, 170), (25, 25, 0)])
    sigma, ell = 0.001, 0.25
    for ti, to, po in geometries:
        j = _scatmech_jones(nk, lam_um, ti, to, po)
        fx = (np.sin(to) * np.cos(po) - np.sin(ti)) / lam_um
        fy = np.sin(to) * np.sin(po) / lam_um
        psd = np.pi * sigma**2 * ell**2 * np.exp(-(np.pi * ell) ** 2 * (fx * fx + fy * fy))
        pref = np.sqrt(16 * np.pi**2 / lam_um**4 * np.cos(ti) * np.cos(to) * psd)
        q = church_q(ti, to, po, nk**2)
        np.testing.assert_allclose(j, -pref * q, rtol=1e-6, atol=1e-9 * np.abs(j).max())


# -- oracle #5: far-field H ------------------------------------------------------------------
def test_h_at_specular_35_degrees():
    h = far_field_h(np.radians(35), np.radians(35), 0.0)
    np.testing.assert_allclose(h, np.diag([-0.819152, 0.819152]), atol=5e-7)


def test_h_closed_form_equals_its_vector_definition():
    rng = np.random.default_rng(7)
    ti, to = rng.uniform(0, 1.5, (2, 300))
    po, pi_src = rng.uniform(-np.pi, np.pi, (2, 300))
    omega = direction(ti, pi_src)
    # viewer azimuth measured from u = -Omega_perp, i.e. from pi_src + pi
    e = direction(to, pi_src + np.pi + po)
    np.testing.assert_allclose(far_field_h_vectors(omega, e), far_field_h(ti, to, po), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(far_field_h(ti, to, po)), -np.cos(ti) * np.cos(to))


def test_h_broadcasts_and_propagates_nan():
    h = far_field_h(np.zeros((2, 1)), np.linspace(0, 1, 3), np.nan)
    assert h.shape == (2, 3, 2, 2) and np.all(np.isnan(h[..., 0, 0]))


# -- obliquity --------------------------------------------------------------------------------
def test_obliquity_factors_are_one_at_specular_and_below_one_elsewhere():
    th = np.linspace(0, 1.5, 7)
    np.testing.assert_allclose(obliquity_c(th, th), 1.0)
    np.testing.assert_allclose(h_obliquity(th, th), np.cos(th))
    c = obliquity_c(th[:, None], th[None, :])
    assert c.shape == (7, 7) and np.all(c <= 1 + 1e-15)
    np.testing.assert_allclose(c, h_obliquity(th[:, None], th[None, :]) ** 2
                               / (np.cos(th[:, None]) * np.cos(th[None, :])))
    assert np.isnan(obliquity_c(np.nan, 0.2))


def test_bad_angle_and_permittivity_messages_show_plain_numbers():
    from scatterkit.polarization import fresnel_coefficients

    with pytest.raises(ValueError, match=r"got -0\.1$"):
        fresnel_coefficients(-0.1, 2.25)
    with pytest.raises(ValueError, match=r"got \(2\.25-1j\)$"):
        fresnel_coefficients(0.1, 2.25 - 1j)
