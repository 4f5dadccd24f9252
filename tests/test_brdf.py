"""BRDF models against hand-computed values, an explicit-vector form, and reciprocity."""

from __future__ import annotations

import numpy as np
import pytest

from reconstruct.ggx import Ggx
from reconstruct.lafortune import Lafortune


def random_pairs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)

    def hemi() -> np.ndarray:
        v = rng.normal(size=(n, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.05
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    return hemi(), hemi()


def cosines(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v)


def lafortune(n: int, rho=(0.5, 0.3, 0.2), cxy=-0.9, cz=0.8, exponent=12.0) -> Lafortune:
    return Lafortune(
        rho_d=np.tile(rho, (n, 1)),
        cxy=np.full((n, 1, 3), cxy),
        cz=np.full((n, 1, 3), cz),
        n=np.full((n, 1), exponent),
    )


def test_lafortune_hand_values() -> None:
    theta = np.radians(35.0)
    u = np.array([[np.sin(theta), 0.0, np.cos(theta)]])
    mirror = np.array([[-np.sin(theta), 0.0, np.cos(theta)]])
    f = lafortune(1, cxy=-1.0, cz=1.0, exponent=10.0).eval(*cosines(u, mirror))
    np.testing.assert_allclose(f, [[0.5 / np.pi + 1.0, 0.3 / np.pi + 1.0, 0.2 / np.pi + 1.0]])
    # Same side (retro direction): base = -(sin^2) + cos^2 = cos(2 theta), to the 10th.
    f = lafortune(1, cxy=-1.0, cz=1.0, exponent=10.0).eval(*cosines(u, u))
    np.testing.assert_allclose(f[0, 0], 0.5 / np.pi + np.cos(2 * theta) ** 10)
    # A lobe whose base is negative contributes nothing.
    f = lafortune(1, cxy=1.0, cz=-1.0, exponent=3.0).eval(*cosines(u, u))
    np.testing.assert_allclose(f[0], np.array([0.5, 0.3, 0.2]) / np.pi)


def test_lafortune_matches_explicit_vector_form_and_is_reciprocal() -> None:
    u, v = random_pairs(500, 1)
    model = lafortune(500)
    f = model.eval(*cosines(u, v))
    base = -0.9 * (u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]) + 0.8 * u[:, 2] * v[:, 2]
    expected = np.array([0.5, 0.3, 0.2]) / np.pi + (np.maximum(base, 0) ** 12.0)[:, None]
    np.testing.assert_allclose(f, expected, rtol=1e-12)
    np.testing.assert_allclose(model.eval(*cosines(v, u)), f, rtol=1e-12)


def ggx(n: int, alpha: float = 0.3) -> Ggx:
    return Ggx(diffuse=np.tile([0.4, 0.2, 0.1], (n, 1)), f0=np.tile([0.04, 0.05, 0.06], (n, 1)),
               alpha=np.full(n, alpha))


def test_ggx_hand_value_at_normal_incidence() -> None:
    z = np.array([[0.0, 0.0, 1.0]])
    f = ggx(1, alpha=0.3).eval(*cosines(z, z))
    d = 1.0 / (np.pi * 0.3**2)
    np.testing.assert_allclose(f[0], np.array([0.4, 0.2, 0.1]) / np.pi
                               + d * np.array([0.04, 0.05, 0.06]) / 4.0)


def test_ggx_matches_explicit_half_vector_form_and_is_reciprocal() -> None:
    u, v = random_pairs(500, 2)
    a = 0.25
    f = ggx(500, a).eval(*cosines(u, v))
    h = (u + v) / np.linalg.norm(u + v, axis=1, keepdims=True)
    d = a**2 / (np.pi * (h[:, 2] ** 2 * (a**2 - 1) + 1) ** 2)

    def g1(w: np.ndarray) -> np.ndarray:
        c = w[:, 2]
        tan2 = (1 - c**2) / c**2
        return 2 / (1 + np.sqrt(1 + a**2 * tan2))

    fres = np.array([0.04, 0.05, 0.06]) + (1 - np.array([0.04, 0.05, 0.06])) * (
        (1 - np.einsum("ij,ij->i", u, h)) ** 5
    )[:, None]
    spec = (d * g1(u) * g1(v) / (4 * u[:, 2] * v[:, 2]))[:, None] * fres
    np.testing.assert_allclose(f, np.array([0.4, 0.2, 0.1]) / np.pi + spec, rtol=1e-9)
    np.testing.assert_allclose(ggx(500, a).eval(*cosines(v, u)), f, rtol=1e-12)


@pytest.mark.parametrize("alpha", [0.1, 0.5])
def test_ggx_specular_energy_is_bounded(alpha: float) -> None:
    """Directional albedo of the specular part stays below 1 (energy conservation)."""
    rng = np.random.default_rng(3)
    n = 200_000
    v = np.array([np.sin(0.6), 0.0, np.cos(0.6)])
    u = rng.normal(size=(n, 3))
    u[:, 2] = np.abs(u[:, 2])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    model = Ggx(np.zeros((n, 3)), np.ones((n, 3)), np.full(n, alpha))
    f = model.eval(u[:, 2], np.full(n, v[2]), u @ v)[:, 0]
    albedo = np.mean(f * u[:, 2]) * 2 * np.pi
    assert 0.5 < albedo <= 1.0 + 3 * np.std(f * u[:, 2]) * 2 * np.pi / np.sqrt(n)
