"""PX4's flight modes as they travel in MAVLink: ``HEARTBEAT.custom_mode`` and DO_SET_MODE.

PX4 packs its mode into the 32-bit ``custom_mode`` as ``px4_custom_mode``: bits 0-15 are
reserved, bits 16-23 hold the main mode and bits 24-31 the sub mode (the sub mode is only
meaningful for the AUTO main mode). ``base_mode`` carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
and, when armed, MAV_MODE_FLAG_SAFETY_ARMED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class MainMode(IntEnum):
    """``PX4_CUSTOM_MAIN_MODE``."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoSubMode(IntEnum):
    """``PX4_CUSTOM_SUB_MODE_AUTO``."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 flight mode: main mode plus sub mode (0 unless the main mode is AUTO)."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        return ((self.main & 0xFF) << 16) | ((self.sub & 0xFF) << 24)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        return cls(main, sub if main == MainMode.AUTO else 0)

    @classmethod
    def from_set_mode(cls, main: float, sub: float) -> Px4Mode:
        """The mode requested by DO_SET_MODE's param2 (main) and param3 (sub)."""
        main_i = int(main) if math.isfinite(main) else 0
        sub_i = int(sub) if math.isfinite(sub) else 0
        return cls(main_i, sub_i if main_i == MainMode.AUTO else 0)

    @property
    def name(self) -> str:
        try:
            main = MainMode(self.main)
        except ValueError:
            return f"UNKNOWN({self.main},{self.sub})"
        if main != MainMode.AUTO:
            return main.name
        try:
            return f"AUTO_{AutoSubMode(self.sub).name}"
        except ValueError:
            return f"AUTO({self.sub})"

    def __str__(self) -> str:
        return self.name


POSCTL = Px4Mode(MainMode.POSCTL)
OFFBOARD = Px4Mode(MainMode.OFFBOARD)
TAKEOFF = Px4Mode(MainMode.AUTO, AutoSubMode.TAKEOFF)
HOLD = Px4Mode(MainMode.AUTO, AutoSubMode.LOITER)
RTL = Px4Mode(MainMode.AUTO, AutoSubMode.RTL)
LAND = Px4Mode(MainMode.AUTO, AutoSubMode.LAND)

SUPPORTED_MODES: frozenset[Px4Mode] = frozenset({POSCTL, OFFBOARD, TAKEOFF, HOLD, RTL, LAND})
"""The modes the mock flies; DO_SET_MODE to any other mode is refused."""


def base_mode(armed: bool) -> int:
    """HEARTBEAT.base_mode of a PX4 vehicle."""
    return MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
