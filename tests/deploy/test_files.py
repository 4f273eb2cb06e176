"""The shipped deployment files: Zenoh accepts every config, every service has a unit that runs it
with a config that exists, and the certificate script makes what the router expects."""

import configparser
import shutil
import subprocess
from pathlib import Path

import json5
import pytest
import zenoh

from aura.up import GROUPS, SERVICE_COMMANDS, Only

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
CONFIGS = sorted((DEPLOY / "zenoh").glob("*.json5"))
UNITS = sorted((DEPLOY / "systemd").glob("*.service"))


def unit(path: Path) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read_string(path.read_text())
    return parser


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_zenoh_reads_every_config(path: Path) -> None:
    conf = zenoh.Config.from_file(str(path))
    assert json5.loads(conf.get_json("transport/link/tls/root_ca_certificate")) == "/etc/aura/certs/ca.pem"
    assert json5.loads(conf.get_json("transport/link/protocols")) == ["tls"]
    assert json5.loads(conf.get_json("scouting/multicast/enabled")) is False


def test_the_router_is_the_only_router_and_denies_by_default() -> None:
    modes = {p.stem: json5.loads(zenoh.Config.from_file(str(p)).get_json("mode")) for p in CONFIGS}
    assert modes.pop("router") == "router"
    assert set(modes.values()) == {"client"}
    acl = json5.loads((DEPLOY / "zenoh" / "router.json5").read_text())["access_control"]
    assert acl["enabled"] is True
    assert acl["default_permission"] == "deny"


def test_every_service_has_a_unit_that_runs_it() -> None:
    by_name = {p.stem.removeprefix("aura-"): unit(p) for p in UNITS}
    assert set(by_name) == {*SERVICE_COMMANDS, "router"}
    for name, parsed in by_name.items():
        service = parsed["Service"]
        argv = service["ExecStart"].split()
        words = ["router"] if name == "router" else list(SERVICE_COMMANDS[name])
        assert argv[1:1 + len(words)] == words, name
        assert argv[-2] == "--zenoh"
        assert (DEPLOY / "zenoh" / Path(argv[-1]).name).is_file(), f"{name} names a config that is not shipped"
        assert service["Restart"] == "always"
        assert service["KillSignal"] == "SIGINT"
        assert parsed["Install"]["WantedBy"] == "multi-user.target"
    # The vehicle's services start after the router beside them; the topside's reach it over the tether.
    for name in GROUPS[Only.edge]:
        assert "aura-router.service" in by_name[name]["Unit"]["After"]


def test_only_agent_b_runs_with_agent_b_identity() -> None:
    identity = {p.stem.removeprefix("aura-"): Path(unit(p)["Service"]["ExecStart"].split()[-1]).stem for p in UNITS}
    assert [name for name, who in identity.items() if who == "agent_b"] == ["agent-b"]
    assert {identity[n] for n in GROUPS[Only.edge]} == {"vehicle"}


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_accepts_every_unit(tmp_path: Path) -> None:
    for path in UNITS:
        # verify insists that the program exists; the install path does not here.
        text = path.read_text().replace("/opt/aura/venv/bin/aura", "/bin/true")
        (tmp_path / path.name).write_text(text)
    result = subprocess.run(["systemd-analyze", "verify", "--man=no", *sorted(map(str, tmp_path.iterdir()))],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0
    assert result.stderr == ""


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")
def test_certificates_name_their_identity_and_share_one_ca(tmp_path: Path) -> None:
    script = DEPLOY / "make-certs.sh"
    env = {"PATH": "/usr/bin:/bin", "ROUTER_HOSTS": "localhost,10.1.2.3"}
    subprocess.run(["bash", str(script), str(tmp_path), "router", "operator"], check=True, capture_output=True, env=env)
    ca = (tmp_path / "ca.pem").read_bytes()
    subprocess.run(["bash", str(script), str(tmp_path), "agent_b"], check=True, capture_output=True, env=env)
    assert (tmp_path / "ca.pem").read_bytes() == ca  # a later certificate joins the same CA

    def show(name: str) -> str:
        return subprocess.run(["openssl", "x509", "-in", str(tmp_path / f"{name}.pem"), "-noout", "-subject", "-ext",
                               "subjectAltName"], check=True, capture_output=True, text=True).stdout

    assert "CN=router" in show("router") or "CN = router" in show("router")
    assert "DNS:localhost" in show("router")
    assert "IP Address:10.1.2.3" in show("router")
    assert "agent_b" in show("agent_b")
    for name in ("router", "operator", "agent_b"):
        verified = subprocess.run(["openssl", "verify", "-CAfile", str(tmp_path / "ca.pem"),
                                   str(tmp_path / f"{name}.pem")], capture_output=True, text=True, check=False)
        assert verified.returncode == 0, verified.stderr
    assert (tmp_path / "agent_b.key").stat().st_mode & 0o077 == 0  # private keys stay private


def test_a_name_that_is_no_common_name_is_refused(tmp_path: Path) -> None:
    result = subprocess.run(["bash", str(DEPLOY / "make-certs.sh"), str(tmp_path), "bad/name"],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 1
    assert "not a usable common name" in result.stderr
    assert not (tmp_path / "ca.key").exists()
