"""Seeded, non-rigidly deformed formations with a known drone-to-slot permutation."""

from __future__ import annotations

import numpy as np


def deformed_formation(
    slots_m: np.ndarray,
    rng: np.random.Generator,
    *,
    rotation_rad: float = 0.25,
    scale: float = 0.1,
    shear: float = 0.1,
    shift_m: float = 2.0,
    warp_m: float = 0.5,
    noise_m: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Scene ``(n, 2)`` and ``truth`` ``(n,)``: drone i is the deformed slot ``truth[i]``.

    A small random affine map (rotation up to ``rotation_rad``, scale ``1 ± scale``, shear up
    to ``shear``, translation up to ``shift_m``), a smooth sinusoidal warp of amplitude
    ``warp_m`` (wavelength 20-60 m) and Gaussian noise ``noise_m``, then the rows shuffled.
    """
    n = len(slots_m)
    ang = rng.uniform(-rotation_rad, rotation_rad)
    sc = rng.uniform(1.0 - scale, 1.0 + scale)
    sh = rng.uniform(-shear, shear)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    a = rot @ np.array([[sc, sh], [0.0, 1.0 / sc]])
    y = slots_m @ a.T + rng.uniform(-shift_m, shift_m, 2)
    k = rng.uniform(0.1, 0.3, 2)
    ph = rng.uniform(0.0, 2.0 * np.pi, 2)
    y = y + warp_m * np.column_stack(
        [np.sin(k[0] * y[:, 1] + ph[0]), np.sin(k[1] * y[:, 0] + ph[1])]
    )
    y = y + rng.normal(0.0, noise_m, y.shape)
    truth = rng.permutation(n)
    return y[truth], truth


def recovery_rate(register, slots_m: np.ndarray, cases: int = 100, **deform) -> float:
    """Fraction of ``cases`` seeded scenes (seeds 0..cases-1) where ``register(scene,
    slots) -> slot_of_drone`` returns the true permutation exactly."""
    hits = 0
    for seed in range(cases):
        scene, truth = deformed_formation(slots_m, np.random.default_rng(seed), **deform)
        hits += bool(np.array_equal(register(scene, slots_m), truth))
    return hits / cases
