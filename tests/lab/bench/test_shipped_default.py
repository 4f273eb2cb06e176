"""`aura bench logs` measures out of the box what deploy/aura.toml ships for a real vehicle."""

import tomllib
from pathlib import Path

import msgspec

from aura.common.profile import Loaded, VehicleProfile, detector_settings
from aura.lab.bench.logs import shipped
from aura.services.detector.config import DetectorSettings
from aura.services.twin.config import TwinSettings

DEPLOY = Path(__file__).resolve().parents[3] / "deploy" / "aura.toml"


def test_the_bench_flies_the_shipped_real_vehicle_default() -> None:
    config = tomllib.loads(DEPLOY.read_text())
    setup = shipped("vectored")
    assert setup.twin == config["twin"]
    assert {k: v for k, v in config["detector"].items() if k != "twin_mode"} == setup.detector
    assert setup.model.twin_mode == config["detector"]["twin_mode"]


def test_a_commissioned_profile_trusts_its_own_attitude_again() -> None:
    config = tomllib.loads(DEPLOY.read_text())
    loaded = Loaded(folder="v", profile=VehicleProfile(name="rov1", frame="vectored", twin={"input": "servo"}),
                    twin_params="v/twin.toml", model="v/normative.json")
    # The services lay the profile's settings over the config file's: what deploy/aura.toml leaves out is back.
    twin = msgspec.convert({**config["twin"], **loaded.twin_settings()}, TwinSettings)
    detector = msgspec.convert({**config["detector"], **detector_settings(loaded)}, DetectorSettings)
    assert twin.follow == [] and detector.leave_out == []
