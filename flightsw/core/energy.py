"""Energy a multicopter spends flying a trajectory.

Level-flight power of a rotary-wing vehicle at horizontal speed V (Zeng, Xu and Zhang,
"Energy Minimization for Wireless Communication With Rotary-Wing UAV", IEEE TWC 2019, eq. 12):

    P(V) = P0 (1 + 3 V^2 / U_tip^2)
         + Pi (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
         + 1/2 d0 rho s A V^3

with that paper's parameters for a 20 N vehicle (P0 blade profile power, Pi induced power in
hover, U_tip rotor tip speed, v0 mean induced velocity in hover, d0 fuselage drag ratio, rho
air density, s rotor solidity, A rotor disc area). To it we add the mechanical work of
speeding up horizontally (m a.v when positive; braking is not recovered) and of climbing
(m g v_up). Hovering costs P(0) = P0 + Pi, about 168 W.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class RotorcraftPowerModel:
    P0_w: float = 79.8563
    Pi_w: float = 88.6279
    U_tip_m_s: float = 120.0
    v0_m_s: float = 4.03
    d0: float = 0.6
    rho_kg_m3: float = 1.225
    s: float = 0.05
    A_m2: float = 0.503
    mass_kg: float = 20.0 / GRAVITY_M_S2

    def level_power_w(self, speed_m_s: np.ndarray) -> np.ndarray:
        v = np.asarray(speed_m_s, dtype=float)
        v2 = v**2
        blade = self.P0_w * (1.0 + 3.0 * v2 / self.U_tip_m_s**2)
        induced = self.Pi_w * np.sqrt(
            np.sqrt(1.0 + v**4 / (4.0 * self.v0_m_s**4)) - v2 / (2.0 * self.v0_m_s**2)
        )
        parasite = 0.5 * self.d0 * self.rho_kg_m3 * self.s * self.A_m2 * v**3
        power: np.ndarray = blade + induced + parasite
        return power

    def power_w(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray) -> np.ndarray:
        """Electrical-equivalent power of each vehicle, ``(n,)`` from ``(n, 3)`` arrays."""
        vel = np.asarray(vel_ned_m_s, dtype=float)
        acc = np.asarray(acc_ned_m_s2, dtype=float)
        speed_h = np.hypot(vel[:, 0], vel[:, 1])
        accel_work = self.mass_kg * np.maximum(0.0, (acc[:, :2] * vel[:, :2]).sum(axis=1))
        climb_work = self.mass_kg * GRAVITY_M_S2 * np.maximum(0.0, -vel[:, 2])
        power: np.ndarray = self.level_power_w(speed_h) + accel_work + climb_work
        return power

    def describe(self) -> str:
        return (
            "rotary-wing level-flight power (Zeng, Xu & Zhang 2019, 20 N vehicle) "
            "+ horizontal acceleration work + climb work, integrated over the flight"
        )
