"""aura.common.config and aura.common.cli: defaults < TOML file < AURA_* variables < flags."""

import json
import os
from pathlib import Path
from typing import Annotated

import msgspec
import pytest
import typer
from typer.testing import CliRunner

from aura.common.bus import zenoh_config
from aura.common.cli import ConfigOption, ConnectOption, ListenOption, ZenohOption, bus_from_flags
from aura.common.config import BusConfig, ConfigError, config_file, env_overrides, load_bus, load_section


class Demo(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    rate: float = 1.0
    name: str = "default"
    label: str | None = None
    enabled: bool = False
    tags: list[str] = []
    count: Annotated[int, msgspec.Meta(ge=0)] = 0


@pytest.fixture(autouse=True)
def no_local_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run in an empty folder so that a developer's ./aura.toml or AURA_* variables cannot leak in."""
    monkeypatch.chdir(tmp_path)
    for name in list(os.environ):
        if name.startswith("AURA_"):
            monkeypatch.delenv(name)


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_defaults_without_file_or_environment() -> None:
    assert load_section("demo", Demo, environ={}) == Demo()
    bus = load_bus(environ={})
    assert bus == BusConfig()
    assert (bus.scouting, bus.connect, bus.listen, bus.root, bus.mode) == (False, [], [], "aura", None)


def test_precedence_defaults_file_environment_flags(tmp_path: Path) -> None:
    path = write(tmp_path / "conf.toml", '[demo]\nrate = 2.0\nname = "file"\ntags = ["f"]\n[other]\nrate = 9.0\n')
    env = {"AURA_DEMO__RATE": "3.0", "AURA_DEMO__ENABLED": "true", "AURA_OTHER__RATE": "8"}
    assert load_section("demo", Demo, environ={}) == Demo()
    assert load_section("demo", Demo, file=path, environ={}) == Demo(rate=2.0, name="file", tags=["f"])
    assert load_section("demo", Demo, file=path, environ=env) == Demo(rate=3.0, name="file", tags=["f"],
                                                                      enabled=True)
    flags = {"rate": 4.0, "name": None, "tags": ["flag"]}  # None: a flag not given
    assert load_section("demo", Demo, file=path, environ=env, overrides=flags) == Demo(
        rate=4.0, name="file", tags=["flag"], enabled=True
    )


def test_environment_values_are_toml_and_text_stays_text() -> None:
    env = {"AURA_DEMO__TAGS": '["a", "b"]', "AURA_DEMO__COUNT": "7", "AURA_DEMO__NAME": "007",
           "AURA_DEMO__LABEL": "true", "AURA_DEMO__RATE": "2.5"}
    assert load_section("demo", Demo, environ=env) == Demo(tags=["a", "b"], count=7, name="007", label="true",
                                                           rate=2.5)
    assert env_overrides("demo", {"AURA_DEMO__COUNT": "7", "AURA_DEMOX__COUNT": "1", "AURA_DEMO_COUNT": "2"}) == {
        "count": 7
    }
    assert load_bus(environ={"AURA_BUS__VEHICLE": "42", "AURA_BUS__ROOT": "fleet/rov42"}).vehicle == "42"


def test_config_file_is_the_flag_else_aura_config_else_local(tmp_path: Path) -> None:
    flag = write(tmp_path / "flag.toml", "[demo]\nname = \"flag\"\n")
    named = write(tmp_path / "named.toml", "[demo]\nname = \"named\"\n")
    assert config_file(None, {}) is None
    local = write(tmp_path / "aura.toml", "[demo]\nname = \"local\"\n")
    assert config_file(None, {}) == Path("aura.toml")
    assert load_section("demo", Demo, environ={}).name == "local"
    assert load_section("demo", Demo, environ={"AURA_CONFIG": str(named)}).name == "named"
    assert load_section("demo", Demo, file=flag, environ={"AURA_CONFIG": str(named)}).name == "flag"
    assert local.exists()


@pytest.mark.parametrize(
    ("toml", "env", "words"),
    [
        ("[demo]\nrat = 2.0\n", {}, ("[demo]", "unknown setting rat", "rate")),
        ("", {"AURA_DEMO__RAT": "2"}, ("[demo]", "AURA_DEMO__RAT")),
        ("[demo]\nrate = \"fast\"\n", {}, ("[demo]", "$.rate", "float")),
        ("[demo]\ncount = -1\n", {}, ("$.count", ">= 0")),
        ("", {"AURA_DEMO__ENABLED": "maybe"}, ("$.enabled", "bool")),
        ("demo = 3\n", {}, ("[demo]", "table")),
    ],
)
def test_bad_settings_are_a_config_error_naming_them(
    tmp_path: Path, toml: str, env: dict[str, str], words: tuple[str, ...]
) -> None:
    path = write(tmp_path / "conf.toml", toml)
    with pytest.raises(ConfigError) as caught:
        load_section("demo", Demo, file=path, environ=env)
    message = str(caught.value)
    assert str(path) in message
    for word in words:
        assert word in message, f"{word!r} not in {message!r}"


def test_unknown_bus_setting_is_rejected(tmp_path: Path) -> None:
    path = write(tmp_path / "conf.toml", "[bus]\nconect = [\"tcp/127.0.0.1:7447\"]\n")
    with pytest.raises(ConfigError, match="conect"):
        load_bus(path, environ={})


def test_missing_or_broken_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_section("demo", Demo, file=tmp_path / "absent.toml", environ={})
    broken = write(tmp_path / "broken.toml", "[demo\nrate = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_section("demo", Demo, file=broken, environ={})


def test_bus_flags_over_file_and_environment(tmp_path: Path) -> None:
    path = write(tmp_path / "conf.toml", '[bus]\nconnect = ["tcp/10.0.0.1:7447"]\nmode = "client"\n')
    env = {"AURA_BUS__LISTEN": '["tcp/127.0.0.1:7000"]'}
    bus = load_bus(path, environ=env)
    assert (bus.mode, bus.connect, bus.listen) == ("client", ["tcp/10.0.0.1:7447"], ["tcp/127.0.0.1:7000"])
    bus = load_bus(path, connect=["tcp/10.0.0.2:7447", "udp/10.0.0.3:7447"], listen=[], environ=env)
    assert bus.connect == ["tcp/10.0.0.2:7447", "udp/10.0.0.3:7447"]
    assert bus.listen == ["tcp/127.0.0.1:7000"]  # an empty flag list is "not given"


def get(conf: object, key: str) -> object:
    return json.loads(conf.get_json(key))  # type: ignore[attr-defined]


def test_zenoh_config_defaults_scouting_off_with_explicit_endpoints() -> None:
    conf = zenoh_config(BusConfig(connect=["tcp/127.0.0.1:7447"], listen=["tcp/127.0.0.1:7448"]))
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7448"]
    assert get(zenoh_config(BusConfig()), "scouting/multicast/enabled") is False
    assert get(zenoh_config(BusConfig(scouting=True)), "scouting/multicast/enabled") is True
    assert get(zenoh_config(BusConfig(mode="client")), "mode") == "client"


def test_zenoh_json5_file_is_honoured(tmp_path: Path) -> None:
    path = write(tmp_path / "zenoh.json5", """{
      // Zenoh's own format, comments and all
      mode: "client",
      connect: { endpoints: ["tcp/192.168.2.2:7447"] },
      scouting: { multicast: { enabled: true } },
    }""")
    conf = zenoh_config(BusConfig(zenoh=str(path)))
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == ["tcp/192.168.2.2:7447"]
    assert get(conf, "scouting/multicast/enabled") is True  # the file decides its scouting
    conf = zenoh_config(BusConfig(zenoh=str(path), connect=["tcp/127.0.0.1:9"], mode="peer"))
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:9"]  # flags on top of the file
    assert get(conf, "mode") == "peer"


def test_zenoh_problems_are_config_errors_naming_them(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"absent\.json5"):
        zenoh_config(BusConfig(zenoh=str(tmp_path / "absent.json5")))
    with pytest.raises(ConfigError, match="nonsense"):
        zenoh_config(BusConfig(connect=["nonsense"]))


def test_cli_flags_reach_the_bus_config(tmp_path: Path) -> None:
    path = write(tmp_path / "conf.toml", '[bus]\nroot = "fleet/rov3"\nlisten = ["tcp/0.0.0.0:7447"]\n')
    zfile = write(tmp_path / "z.json5", "{}")
    seen: list[BusConfig] = []
    app = typer.Typer()

    @app.command()
    def serve(config: ConfigOption = None, zenoh: ZenohOption = None, connect: ConnectOption = None,
              listen: ListenOption = None) -> None:
        seen.append(bus_from_flags(config, zenoh, connect, listen))

    args = ["--config", str(path), "--zenoh", str(zfile), "--connect", "tcp/10.0.0.1:7447", "-e",
            "tcp/10.0.0.2:7447"]
    result = CliRunner().invoke(app, args, env={})
    assert result.exit_code == 0, result.output
    assert seen[-1] == BusConfig(zenoh=str(zfile), root="fleet/rov3", listen=["tcp/0.0.0.0:7447"],
                                 connect=["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"])
    result = CliRunner().invoke(app, ["--listen", "tcp/127.0.0.1:1", "-l", "tcp/127.0.0.1:2"],
                                env={"AURA_CONFIG": str(path)})
    assert result.exit_code == 0, result.output
    assert seen[-1].listen == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert seen[-1].root == "fleet/rov3"


def test_a_session_told_where_to_connect_retries_every_second_at_most_unless_its_file_says() -> None:
    conf = zenoh_config(BusConfig(connect=["tcp/127.0.0.1:7447"]))
    assert get(conf, "connect/retry")["period_max_ms"] == 1000  # back within a second of a restarted router
    assert get(zenoh_config(BusConfig()), "connect/retry") is None  # nowhere to connect: Zenoh's own
