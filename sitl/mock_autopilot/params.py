"""The PX4 parameters a mock vehicle knows, and their MAVLink encoding.

PX4 speaks the PARAM protocol with *bytewise* encoding: an INT32 parameter travels as the
four bytes of the int reinterpreted as the float ``param_value``; a REAL32 parameter is the
float itself. (MAVSDK's parameter client decodes PX4's values bytewise; it casts only for
ArduPilot.) Every value is stored as it travels, i.e. floats rounded to float32.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields

from sitl.dynamics import MulticopterParams

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

_DYN = MulticopterParams()


@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: int  # MAV_PARAM_TYPE_INT32 or MAV_PARAM_TYPE_REAL32
    default: float
    minimum: float
    maximum: float
    help: str


def _f(name: str, default: float, lo: float, hi: float, help_text: str) -> ParamSpec:
    return ParamSpec(name, MAV_PARAM_TYPE_REAL32, default, lo, hi, help_text)


def _i(name: str, default: int, lo: int, hi: int, help_text: str) -> ParamSpec:
    return ParamSpec(name, MAV_PARAM_TYPE_INT32, default, lo, hi, help_text)


PX4_PARAMS: tuple[ParamSpec, ...] = (
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "takeoff altitude above home [m]"),
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "offboard setpoint timeout [s]"),
    _i("COM_OBL_RC_ACT", 0, 0, 7, "offboard loss (0-2 manual: Return without RC; 3-7 as PX4)"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "auto-disarm when armed and not taken off [s]"),
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "auto-disarm after landing [s]"),
    _i("COM_DL_LOSS_T", 10, 5, 300, "GCS connection loss time [s]; arming needs a GCS link"),
    _f("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "land detector trigger time [s]"),
    _f("MPC_XY_VEL_MAX", _DYN.MPC_XY_VEL_MAX, 0.0, 20.0, "max horizontal speed [m/s]"),
    _f("MPC_XY_CRUISE", 5.0, 0.0, 20.0, "horizontal speed of auto modes [m/s]"),
    _f("MPC_ACC_HOR", _DYN.MPC_ACC_HOR, 2.0, 15.0, "max horizontal acceleration [m/s^2]"),
    _f("MPC_Z_VEL_MAX_UP", _DYN.MPC_Z_VEL_MAX_UP, 0.5, 8.0, "max climb rate [m/s]"),
    _f("MPC_Z_VEL_MAX_DN", _DYN.MPC_Z_VEL_MAX_DN, 0.5, 4.0, "max descent rate [m/s]"),
    _f("MPC_ACC_UP_MAX", _DYN.MPC_ACC_UP_MAX, 1.0, 15.0, "max upward acceleration [m/s^2]"),
    _f("MPC_ACC_DOWN_MAX", _DYN.MPC_ACC_DOWN_MAX, 1.0, 15.0, "max downward accel [m/s^2]"),
    _f("MPC_XY_P", _DYN.MPC_XY_P, 0.0, 2.0, "horizontal position gain [1/s]"),
    _f("MPC_Z_P", _DYN.MPC_Z_P, 0.1, 1.5, "vertical position gain [1/s]"),
    _f("MPC_XY_VEL_P_ACC", _DYN.MPC_XY_VEL_P_ACC, 1.2, 5.0, "horizontal velocity gain"),
    _f("MPC_Z_VEL_P_ACC", _DYN.MPC_Z_VEL_P_ACC, 2.0, 15.0, "vertical velocity gain"),
    _f("MPC_XY_VEL_I_ACC", _DYN.MPC_XY_VEL_I_ACC, 0.0, 60.0, "horizontal velocity integral gain"),
    _f("MPC_XY_VEL_D_ACC", _DYN.MPC_XY_VEL_D_ACC, 0.0, 2.0, "horizontal velocity derivative gain"),
    _f("MPC_Z_VEL_I_ACC", _DYN.MPC_Z_VEL_I_ACC, 0.2, 3.0, "vertical velocity integral gain"),
    _f("MPC_TILTMAX_AIR", _DYN.MPC_TILTMAX_AIR, 20.0, 89.0, "maximum tilt in air [deg]"),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "takeoff climb rate [m/s]"),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 4.0, "landing descent rate near ground [m/s]"),
    _f("MPC_LAND_ALT1", 10.0, 0.0, 122.0, "altitude to start slowing the descent [m]"),
    _f("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "altitude below which to land at MPC_LAND_SPEED [m]"),
    _f("MPC_YAWRAUTO_MAX", 45.0, 0.0, 360.0, "max yaw rate of position control [deg/s]"),
    _f("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "return altitude above home [m]"),
    _i("SYS_FAILURE_EN", 0, 0, 1, "allow MAV_CMD_INJECT_FAILURE"),
    _i("EKF2_NOAID_TOUT", 5_000_000, 500_000, 10_000_000, "dead reckoning without GNSS [us]"),
    _i("MAV_SYS_ID", 1, 1, 250, "MAVLink system id (read at boot)"),
    _f("BAT1_CAPACITY", 5000.0, -1.0, 100000.0, "battery capacity [mAh]"),
)

DYNAMICS_PARAM_NAMES: frozenset[str] = frozenset(
    f.name for f in fields(MulticopterParams) if f.name.startswith("MPC_")
)
"""Parameters that go straight into the vehicle's :class:`MulticopterParams`."""


def _f32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def encode_bytewise(param_type: int, value: float) -> float:
    """The float that carries ``value`` in PARAM_VALUE / PARAM_SET (PX4's bytewise encoding)."""
    if param_type == MAV_PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return _f32(value)


def decode_bytewise(param_type: int, wire: float) -> float:
    """The value carried by ``wire`` for ``param_type`` (inverse of :func:`encode_bytewise`)."""
    if param_type == MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return _f32(wire)


class ParamError(ValueError):
    """A PARAM_SET that cannot be applied (unknown name, wrong type, out of range)."""


class ParamStore:
    """One vehicle's parameter values, in :data:`PX4_PARAMS` order (the PARAM index)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._specs = {s.name: s for s in PX4_PARAMS}
        self._order = [s.name for s in PX4_PARAMS]
        self._values = {s.name: self._coerce(s, s.default) for s in PX4_PARAMS}
        for name, value in (overrides or {}).items():
            self.set(name, value)

    @staticmethod
    def _coerce(spec: ParamSpec, value: float) -> float:
        if spec.type == MAV_PARAM_TYPE_INT32:
            return float(round(value))
        return _f32(value)

    def __len__(self) -> int:
        return len(self._order)

    def __contains__(self, name: str) -> bool:
        return name in self._specs

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    @property
    def names(self) -> list[str]:
        return list(self._order)

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def index(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def set(self, name: str, value: float, param_type: int | None = None) -> float:
        """Set ``name``; return the stored value. Raises :class:`ParamError`."""
        spec = self._specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        if param_type is not None and param_type != spec.type:
            raise ParamError(f"{name}: wrong type {param_type} (is {spec.type})")
        if value != value or not (spec.minimum <= value <= spec.maximum):
            raise ParamError(f"{name}: {value} outside [{spec.minimum}, {spec.maximum}]")
        stored = self._coerce(spec, value)
        self._values[name] = stored
        return stored

    def wire(self, name: str) -> tuple[float, int]:
        """``(param_value, param_type)`` of PARAM_VALUE for ``name``."""
        spec = self._specs[name]
        return encode_bytewise(spec.type, self._values[name]), spec.type

    def dynamics_params(self, base: MulticopterParams | None = None) -> MulticopterParams:
        """``base`` (default model values) with this store's MPC_* values."""
        base = base if base is not None else MulticopterParams()
        return base.with_values(**{n: self._values[n] for n in DYNAMICS_PARAM_NAMES})
