"""The agent makes the autopilot's offboard-loss action the swarm's, and refuses to fly when
the autopilot does not keep it (PX4's default without RC flies Return through the swarm)."""

from __future__ import annotations

import asyncio

import pytest

from flightsw.autopilot import AutopilotError, MavsdkAutopilot
from flightsw.errors import ConfigError
from flightsw.scenario_file import parse_scenario
from tests.conftest import SCENARIOS


class FakeParams:
    """MAVSDK's param plugin over a dict; ``stuck`` names a parameter whose sets are
    acknowledged but not applied (a firmware that clamps or ignores it)."""

    def __init__(self, values: dict[str, int], stuck: str | None = None) -> None:
        self.values, self.stuck, self.sets = dict(values), stuck, []

    async def set_param_int(self, name: str, value: int) -> None:
        self.sets.append((name, value))
        if name != self.stuck:
            self.values[name] = value

    async def get_param_int(self, name: str) -> int:
        return self.values[name]


def _autopilot(params: FakeParams) -> MavsdkAutopilot:
    ap = MavsdkAutopilot("udpin://127.0.0.1:0")
    ap._param = params
    return ap


@pytest.mark.parametrize(("action", "value"), [("hold", 5), ("land", 4), ("return", 3)])
def test_the_offboard_loss_action_is_set_and_read_back(action, value):
    params = FakeParams({"COM_OBL_RC_ACT": 0})
    asyncio.run(_autopilot(params).set_offboard_loss(action))
    assert params.sets == [("COM_OBL_RC_ACT", value)] and params.values["COM_OBL_RC_ACT"] == value


def test_a_value_that_does_not_read_back_refuses_the_flight():
    params = FakeParams({"COM_OBL_RC_ACT": 0}, stuck="COM_OBL_RC_ACT")
    with pytest.raises(AutopilotError, match="keeps COM_OBL_RC_ACT = 0 after setting 5"):
        asyncio.run(_autopilot(params).set_offboard_loss("hold"))


def test_unchanged_leaves_the_autopilots_value(caplog):
    params = FakeParams({"COM_OBL_RC_ACT": 0})
    with caplog.at_level("WARNING"):
        asyncio.run(_autopilot(params).set_offboard_loss("unchanged"))
    assert params.sets == [] and "flies Return" in caplog.text


def test_an_unknown_offboard_loss_action_names_the_key_and_the_choices():
    text = (SCENARIOS / "demo_v3.toml").read_text()
    text = text.replace("[mission]\n", '[mission]\noffboard_loss = "rtl"\n')
    with pytest.raises(ConfigError) as err:
        parse_scenario(text, "x.toml")
    message = str(err.value)
    assert "x.toml" in message and "mission.offboard_loss" in message
    assert "hold" in message and "unchanged" in message
