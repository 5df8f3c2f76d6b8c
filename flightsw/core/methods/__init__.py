"""The formation methods, each behind :class:`~flightsw.core.methods.base.FormationMethod`:
cpsr (the paper's), and the baselines unique (dedicated leader), orca (reactive) and brake
(stop while threatened). A new method is a new module here and its line in :data:`METHODS`
(and its name in :data:`flightsw.core.config.MethodName`)."""

from __future__ import annotations

from collections.abc import Callable

from flightsw.core.config import MethodConfig
from flightsw.core.methods.base import FormationMethod
from flightsw.core.methods.brake import Brake
from flightsw.core.methods.cpsr import Cpsr
from flightsw.core.methods.orca import Orca
from flightsw.core.methods.unique import Unique
from flightsw.core.orca import OrcaParams

METHODS: dict[str, Callable[[MethodConfig], FormationMethod]] = {
    "cpsr": lambda cfg: Cpsr(),
    "unique": lambda cfg: Unique(),
    "orca": lambda cfg: Orca(
        OrcaParams(time_horizon_s=cfg.orca_time_horizon_s, margin_m=cfg.orca_margin_m)
    ),
    "brake": lambda cfg: Brake(),
}


def method_from_config(cfg: MethodConfig) -> FormationMethod:
    return METHODS[cfg.name](cfg)


__all__ = ["METHODS", "FormationMethod", "method_from_config"]
