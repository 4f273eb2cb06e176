"""The supervision policy and the children's command lines, without processes."""

import signal
from pathlib import Path

import pytest

from aura.up import (
    DEFAULT_HUB,
    GROUPS,
    IDENTITIES,
    OFF_BY_DEFAULT,
    ROUTER,
    SERVICE_COMMANDS,
    Only,
    Plan,
    RestartPolicy,
    build_commands,
    describe_exit,
    dialable,
)


def test_backoff_doubles_up_to_the_maximum() -> None:
    policy = RestartPolicy(initial=0.5, factor=2.0, maximum=3.0)
    assert [policy.delay(n) for n in range(1, 6)] == [0.5, 1.0, 2.0, 3.0, 3.0]
    assert policy.delay(0) == 0.0


def test_every_service_is_due_at_once_in_order() -> None:
    plan = Plan(["a", "b", "c"], RestartPolicy())
    assert plan.due(0.0) == ["a", "b", "c"]
    plan.started("b", 0.0)
    assert plan.due(0.0) == ["a", "c"]


def test_repeated_crashes_back_off_and_a_long_run_resets() -> None:
    plan = Plan(["svc"], RestartPolicy(initial=1.0, factor=2.0, maximum=60.0, stable_after=10.0))
    now = 0.0
    delays = []
    for _ in range(3):
        plan.started("svc", now)
        now += 0.5  # a crash soon after start
        decision = plan.exited("svc", 1, now)
        delays.append(decision.restart_in)
        assert plan.due(now) == []
        assert plan.due(now + decision.restart_in) == ["svc"]
        now += decision.restart_in
    assert delays == [1.0, 2.0, 4.0]
    plan.started("svc", now)
    decision = plan.exited("svc", -9, now + 100.0)  # ran long enough to count as healthy
    assert decision.restart_in == 1.0
    assert decision.restarts == 4
    assert decision.code == -9


def test_services_back_off_independently() -> None:
    plan = Plan(["a", "b"], RestartPolicy(initial=1.0, stable_after=10.0))
    for name in ("a", "b"):
        plan.started(name, 0.0)
    plan.exited("a", 1, 0.1)
    plan.started("a", 1.1)
    assert plan.exited("a", 1, 1.2).restart_in == 2.0
    assert plan.exited("b", 1, 1.2).restart_in == 1.0
    assert plan.next_due() == pytest.approx(2.2)


def test_repeated_names_are_refused() -> None:
    with pytest.raises(ValueError, match="repeat"):
        Plan(["a", "a"], RestartPolicy())


def test_exit_descriptions_name_codes_and_signals() -> None:
    assert describe_exit(3) == "code 3"
    assert describe_exit(-signal.SIGKILL) == "signal SIGKILL"


def test_groups_cover_every_service_once() -> None:
    assert sorted(GROUPS[Only.edge] + GROUPS[Only.host] + OFF_BY_DEFAULT) == sorted(SERVICE_COMMANDS)


def test_without_endpoints_the_services_meet_at_a_hub() -> None:
    commands = build_commands(["twin", "detector"], python="py", log_level="DEBUG")
    assert list(commands) == [ROUTER, "twin", "detector"]
    assert commands[ROUTER] == ["py", "-m", "aura.up", ROUTER, "--listen", DEFAULT_HUB, "--log-level", "DEBUG"]
    assert commands["twin"] == ["py", "-m", "aura", "twin", "--connect", DEFAULT_HUB, "--log-level", "DEBUG"]


def test_a_wildcard_hub_is_dialled_on_loopback() -> None:
    commands = build_commands(["agent-b"], python="py", listen=["tcp/0.0.0.0:9000"], connect=["tcp/10.0.0.2:7447"])
    assert commands[ROUTER][3:] == [ROUTER, "--connect", "tcp/10.0.0.2:7447", "--listen", "tcp/0.0.0.0:9000",
                                    "--log-level", "INFO"]
    # The service dials the local hub first; the remote endpoint stays as a second way in.
    assert commands["agent-b"][3:7] == ["agent-b", "--connect", "tcp/127.0.0.1:9000", "--connect"]


def test_a_zenoh_file_goes_through_unchanged_and_starts_no_hub() -> None:
    commands = build_commands(["telemetry"], python="py", config="aura.toml", zenoh="/etc/aura/vehicle.json5")
    assert list(commands) == ["telemetry"]
    assert commands["telemetry"] == ["py", "-m", "aura", "telemetry", "--config", "aura.toml",
                                     "--zenoh", "/etc/aura/vehicle.json5", "--log-level", "INFO"]


def test_stand_in_commands_and_unknown_names() -> None:
    stand_ins = {"x": ["fake", "service"]}
    commands = build_commands(["x"], python="py", connect=["tcp/h:1"], service_commands=stand_ins)
    assert commands == {"x": ["py", "-m", "aura", "fake", "service", "--connect", "tcp/h:1", "--log-level", "INFO"]}
    with pytest.raises(ValueError, match="unknown service"):
        build_commands(["nope"], service_commands=stand_ins)


@pytest.mark.parametrize(
    ("endpoint", "expected"),
    [
        ("tcp/0.0.0.0:7447", "tcp/127.0.0.1:7447"),
        ("tcp/[::]:7447", "tcp/[::1]:7447"),
        ("tls/192.168.2.2:7447", "tls/192.168.2.2:7447"),
        ("unixsock-stream/tmp/sock", "unixsock-stream/tmp/sock"),
    ],
)
def test_dialable(endpoint: str, expected: str) -> None:
    assert dialable(endpoint) == expected


def test_a_zenoh_folder_gives_each_service_its_identity(tmp_path: Path) -> None:
    commands = build_commands(["twin", "agent-a", "agent-b", "memory"], python="py", zenoh=tmp_path)
    assert [c[c.index("--zenoh") + 1] for c in commands.values()] == [
        str(tmp_path / "vehicle.json5"), str(tmp_path / "topside.json5"), str(tmp_path / "agent_b.json5"),
        str(tmp_path / "memory.json5")]


def test_every_service_has_an_identity_with_a_shipped_config() -> None:
    deploy = Path(__file__).resolve().parents[3] / "deploy" / "zenoh"
    assert set(IDENTITIES) == set(SERVICE_COMMANDS)
    assert all((deploy / f"{identity}.json5").is_file() for identity in IDENTITIES.values())
