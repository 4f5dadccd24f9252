"""The radiometric scale's sensitivity to its LED's position, which carries the LED's
covariance into the scale's standard deviation, against closed forms and brute force."""

from __future__ import annotations

import numpy as np

from calibration.radiometry import position_gradient, robust_scale, scale_from_view


def test_an_led_straight_above_its_point_scales_as_its_height_squared() -> None:
    """cos / d^2 = 1 / h^2 below the LED: d(log k)/dh = 2 / h, nothing sideways."""
    h = 0.4
    grad = position_gradient([(np.zeros((1, 3)), np.eye(4))], np.array([0.0, 0.0, h]))
    assert np.allclose(grad, [0.0, 0.0, 2.0 / h], atol=1e-6)


def test_the_gradient_is_that_of_the_scale_itself_over_a_turned_plate() -> None:
    """White print seen in two views (the plate turned), the LED off to one side: the
    gradient matches the robust scale recomputed with the LED moved by 2 mm along each axis,
    within 2% of its size."""
    rng = np.random.default_rng(2)
    led = np.array([0.35, -0.25, 0.3])
    k_true = 5.0e4
    views, values = [], []
    for angle in (0.0, 1.2):
        points = np.c_[rng.uniform(-0.08, 0.08, (400, 2)), np.zeros(400)]
        world_from_obj = np.eye(4)
        c, s = np.cos(angle), np.sin(angle)
        world_from_obj[:2, :2] = [[c, -s], [s, c]]
        obj_from_world = np.linalg.inv(world_from_obj)
        light_obj = obj_from_world[:3, :3] @ led + obj_from_world[:3, 3]
        ratio = scale_from_view(np.ones((1, 400, 3)), np.zeros((1, 400)),
                                np.c_[np.arange(400), np.zeros(400, int)], points,
                                light_obj, 0.9)
        views.append((points, obj_from_world))
        values.append(k_true / ratio[:, :1])  # the HDR value that gives k_true at the truth

    def scale(position: np.ndarray) -> float:
        parts = []
        for (points, obj_from_world), value in zip(views, values, strict=True):
            light_obj = obj_from_world[:3, :3] @ position + obj_from_world[:3, 3]
            rgb = np.repeat(value[None, :, :], 3, axis=2)
            parts.append(scale_from_view(rgb, np.zeros((1, 400)),
                                         np.c_[np.arange(400), np.zeros(400, int)], points,
                                         light_obj, 0.9))
        return float(robust_scale(np.concatenate(parts)).k[0])

    grad = position_gradient(views, led)
    brute = np.array([(np.log(scale(led + e)) - np.log(scale(led - e))) / 4e-3
                      for e in np.eye(3) * 2e-3])
    assert np.abs(grad - brute).max() < 0.02 * np.linalg.norm(brute), (grad, brute)
