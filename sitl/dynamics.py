"""Multicopter translational dynamics under a PX4-like position controller.

The model stands in for PX4's multicopter position control (``mc_pos_control``) and the
vehicle under it, for N vehicles at once (arrays of shape ``(n, 3)``, NED, SI units):

1. position loop: ``v_cmd = v_ff + MPC_XY_P * (p_sp - p)`` (``MPC_Z_P`` vertically),
   horizontal speed clamped to ``MPC_XY_VEL_MAX``, climb to ``MPC_Z_VEL_MAX_UP`` and descent
   to ``MPC_Z_VEL_MAX_DN``, as PX4 does;
2. velocity loop: ``a_cmd = a_ff + MPC_XY_VEL_P_ACC * (v_cmd - v)``, horizontal acceleration
   clamped to ``MPC_ACC_HOR``, vertical to ``MPC_ACC_UP_MAX`` / ``MPC_ACC_DOWN_MAX``;
3. the attitude loop and thrust response as a first-order lag of ``tau_s`` on acceleration;
4. optional process noise: a random acceleration (wind gusts), white or first-order
   Gauss-Markov with correlation time ``gust_tau_s``, seeded.

Setpoint fields may be NaN, as in MAVLink's SET_POSITION_TARGET: a NaN position component
means "no position control on that axis" (velocity only), a NaN velocity means no
feed-forward. The model knows nothing of MAVLink, agents or simulators, so the fast simulator
and the mock autopilot fly the same vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class MulticopterParams:
    """Controller limits and gains, named after the PX4 parameters they stand for."""

    MPC_XY_P: float = 0.95
    MPC_Z_P: float = 1.0
    MPC_XY_VEL_P_ACC: float = 1.8
    MPC_Z_VEL_P_ACC: float = 4.0
    MPC_XY_VEL_MAX: float = 12.0
    MPC_Z_VEL_MAX_UP: float = 3.0
    MPC_Z_VEL_MAX_DN: float = 1.5
    MPC_ACC_HOR: float = 3.0
    MPC_ACC_UP_MAX: float = 4.0
    MPC_ACC_DOWN_MAX: float = 3.0
    MPC_XY_VEL_I_ACC: float = 0.4
    MPC_XY_VEL_D_ACC: float = 0.2
    MPC_Z_VEL_I_ACC: float = 2.0
    MPC_TILTMAX_AIR: float = 45.0
    """Maximum tilt (deg): in offboard the only horizontal acceleration limit,
    g * tan(MPC_TILTMAX_AIR) (``PositionControl.cpp``, ``_accelerationControl``)."""
    tau_s: float = 0.1
    """Time constant of the attitude/thrust response (first-order lag on acceleration)."""
    accel_noise_m_s2: float = 0.0
    """Standard deviation of a random acceleration (gusts), per axis."""
    gust_tau_s: float = 0.0
    """Correlation time of that acceleration; 0: white (drawn anew every step)."""

    def with_values(self, **values: float) -> MulticopterParams:
        """A copy with some parameters changed (e.g. from a PARAM_SET)."""
        known = {f.name for f in fields(self)}
        unknown = set(values) - known
        if unknown:
            raise KeyError(f"unknown multicopter parameter(s): {sorted(unknown)}")
        return replace(self, **values)


@dataclass
class MulticopterState:
    """Translational state of n vehicles. Arrays ``(n, 3)`` in a local NED frame."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.pos_ned_m = np.asarray(self.pos_ned_m, dtype=float).reshape(-1, 3)
        self.vel_ned_m_s = np.asarray(self.vel_ned_m_s, dtype=float).reshape(-1, 3)
        if self.acc_ned_m_s2 is None:
            self.acc_ned_m_s2 = np.zeros_like(self.pos_ned_m)
        else:
            self.acc_ned_m_s2 = np.asarray(self.acc_ned_m_s2, dtype=float).reshape(-1, 3)

    @classmethod
    def at_rest(cls, pos_ned_m: np.ndarray) -> MulticopterState:
        pos = np.array(pos_ned_m, dtype=float).reshape(-1, 3)
        return cls(pos, np.zeros_like(pos))


def _zero_nan(x: np.ndarray) -> np.ndarray:
    """NaN (an uncontrolled setpoint component) counts as zero."""
    nan = np.isnan(x)
    return np.where(nan, 0.0, x) if nan.any() else x


def _clamp_norm_xy(vec: np.ndarray, limit: np.ndarray | float) -> np.ndarray:
    """Scale the horizontal part of each row so that its norm is at most ``limit``."""
    norm = np.hypot(vec[:, 0], vec[:, 1])
    scale = np.minimum(1.0, np.asarray(limit) / np.maximum(norm, 1e-12))
    out = vec.copy()
    out[:, 0] *= scale
    out[:, 1] *= scale
    return out


class Multicopter:
    """Advances n vehicles tracking position / velocity / acceleration setpoints.

    ``params`` may be one :class:`MulticopterParams` for all vehicles or one per vehicle
    (a PARAM_SET on one mock vehicle changes only that vehicle).
    """

    def __init__(
        self,
        params: MulticopterParams | list[MulticopterParams],
        n: int,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.n = n
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._gust = np.zeros((n, 3))
        """The correlated part of the disturbance (the world's, not the vehicle's state)."""
        self._vel_int = np.zeros((n, 3))
        """The velocity PID's integral (offboard vehicles only, :meth:`step_offboard`)."""
        self.set_params(params)

    def set_params(self, params: MulticopterParams | list[MulticopterParams]) -> None:
        plist = [params] * self.n if isinstance(params, MulticopterParams) else list(params)
        if len(plist) != self.n:
            raise ValueError(f"need {self.n} parameter sets, got {len(plist)}")
        self.params = plist
        self._arrays = {
            f.name: np.array([getattr(p, f.name) for p in plist], dtype=float)
            for f in fields(MulticopterParams)
        }
        a = self._arrays
        self._pos_gain = np.stack([a["MPC_XY_P"], a["MPC_XY_P"], a["MPC_Z_P"]], axis=1)
        self._vel_gain = np.stack(
            [a["MPC_XY_VEL_P_ACC"], a["MPC_XY_VEL_P_ACC"], a["MPC_Z_VEL_P_ACC"]], axis=1
        )
        self._noisy = bool(np.any(a["accel_noise_m_s2"] > 0.0))
        zero = np.zeros(self.n)
        self._vel_i = np.stack(
            [a["MPC_XY_VEL_I_ACC"], a["MPC_XY_VEL_I_ACC"], a["MPC_Z_VEL_I_ACC"]], 1
        )
        self._vel_d = np.stack([a["MPC_XY_VEL_D_ACC"], a["MPC_XY_VEL_D_ACC"], zero], axis=1)
        self._alphas: dict[float, np.ndarray] = {}

    def step(
        self,
        state: MulticopterState,
        dt_s: float,
        pos_sp_ned_m: np.ndarray,
        vel_ff_ned_m_s: np.ndarray | None = None,
        acc_ff_ned_m_s2: np.ndarray | None = None,
    ) -> MulticopterState:
        """Advance ``state`` by ``dt_s`` toward the setpoints (each ``(n, 3)``, NaN allowed).

        Returns a new state; ``state`` is not modified.
        """
        return self._step(state, dt_s, pos_sp_ned_m, vel_ff_ned_m_s, acc_ff_ned_m_s2, None)

    def step_offboard(
        self,
        state: MulticopterState,
        dt_s: float,
        pos_sp_ned_m: np.ndarray,
        vel_ff_ned_m_s: np.ndarray,
        acc_ff_ned_m_s2: np.ndarray,
        offboard: np.ndarray,
    ) -> MulticopterState:
        """:meth:`step`, with vehicles ``offboard`` ``(n,)`` flown as PX4 flies offboard
        setpoints (``mc_pos_control/PositionControl/PositionControl.cpp``): no trajectory
        generator and no ``MPC_ACC_HOR``; a velocity PID (``MPC_*_VEL_P/I/D_ACC``, the D
        term on the vehicle's acceleration) whose output only the tilt limit
        (``MPC_TILTMAX_AIR``) bounds."""
        return self._step(state, dt_s, pos_sp_ned_m, vel_ff_ned_m_s, acc_ff_ned_m_s2,
                          np.asarray(offboard, dtype=bool))  # fmt: skip

    def _step(self, state, dt_s, pos_sp_ned_m, vel_ff_ned_m_s, acc_ff_ned_m_s2, offboard):
        a = self._arrays
        pos_sp = np.asarray(pos_sp_ned_m, dtype=float).reshape(self.n, 3)
        # A feed-forward not given is zero (no NaN to clear).
        vel_ff = (
            np.zeros((self.n, 3))
            if vel_ff_ned_m_s is None
            else _zero_nan(np.asarray(vel_ff_ned_m_s, dtype=float).reshape(self.n, 3))
        )
        acc_ff = (
            np.zeros((self.n, 3))
            if acc_ff_ned_m_s2 is None
            else _zero_nan(np.asarray(acc_ff_ned_m_s2, dtype=float).reshape(self.n, 3))
        )
        pos_err = _zero_nan(pos_sp - state.pos_ned_m)
        vel_cmd = vel_ff + self._pos_gain * pos_err
        vel_cmd = _clamp_norm_xy(vel_cmd, a["MPC_XY_VEL_MAX"])
        vel_cmd[:, 2] = np.clip(vel_cmd[:, 2], -a["MPC_Z_VEL_MAX_UP"], a["MPC_Z_VEL_MAX_DN"])

        vel_err = vel_cmd - state.vel_ned_m_s
        acc_cmd = acc_ff + self._vel_gain * vel_err
        limit = a["MPC_ACC_HOR"]
        if offboard is not None and offboard.any():
            on = offboard[:, None]
            acc_cmd = np.where(
                on, acc_cmd + self._vel_int - self._vel_d * state.acc_ned_m_s2, acc_cmd
            )
            tilt_limit = GRAVITY_M_S2 * np.tan(np.radians(a["MPC_TILTMAX_AIR"]))
            limit = np.where(offboard, tilt_limit, limit)
            grown = np.clip(self._vel_int + self._vel_i * vel_err * dt_s, -tilt_limit[:, None],
                            tilt_limit[:, None])  # fmt: skip
            self._vel_int = np.where(on, grown, 0.0)
        elif offboard is not None:
            self._vel_int[:] = 0.0
        acc_cmd = _clamp_norm_xy(acc_cmd, limit)
        acc_cmd[:, 2] = np.clip(acc_cmd[:, 2], -a["MPC_ACC_UP_MAX"], a["MPC_ACC_DOWN_MAX"])

        # First-order response of the achieved acceleration (exact discretisation).
        alpha = self._response(dt_s)
        acc = state.acc_ned_m_s2 + alpha * (acc_cmd - state.acc_ned_m_s2)
        acc_total = acc
        if self._noisy:
            acc_total = acc + self._disturbance(dt_s)
        vel = state.vel_ned_m_s + acc_total * dt_s
        pos = state.pos_ned_m + 0.5 * (state.vel_ned_m_s + vel) * dt_s
        return MulticopterState(pos, vel, acc)

    def _response(self, dt_s: float) -> np.ndarray:
        """The fraction of the way to the commanded acceleration the achieved one goes in
        ``dt_s``, ``(n, 1)`` (one per step length: a simulator steps at one or two)."""
        alpha = self._alphas.get(dt_s)
        if alpha is None:
            if len(self._alphas) >= 4:  # steps of varying length: keep none for long
                self._alphas.clear()
            alpha = self._alphas[dt_s] = (1.0 - np.exp(-dt_s / self._arrays["tau_s"]))[:, None]
        return alpha

    def _disturbance(self, dt_s: float) -> np.ndarray:
        """The gust acceleration over the next ``dt_s``, ``(n, 3)``: white where
        ``gust_tau_s`` is 0, else a Gauss-Markov process of the same standard deviation
        (exact discretisation)."""
        a = self._arrays
        sigma = a["accel_noise_m_s2"][:, None]
        tau = a["gust_tau_s"][:, None]
        draw = self._rng.standard_normal((self.n, 3))
        with np.errstate(divide="ignore"):
            phi = np.where(tau > 0.0, np.exp(-dt_s / np.where(tau > 0.0, tau, 1.0)), 0.0)
        self._gust = phi * self._gust + sigma * np.sqrt(1.0 - phi**2) * draw
        return self._gust
