"""TLS and access control on the link, with the shipped configs: a real router process (`aura router`
on deploy/zenoh/router.json5) on a free port, certificates made by deploy/make-certs.sh, and clients
opened through AURA's own bus adapter with deploy/zenoh/<identity>.json5.

Only the operator may publish operator turns, the operator and agent_b nominal marks and false alarms,
and only agent_b diagnoses; a rogue with a certificate from the same CA is refused on each of them.
"""

import queue
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, suppress
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from aura.common.bus import Bus, open_bus
from aura.common.config import BusConfig

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
DEADLINE = 10.0
PROTECTED = ("aura/dialog/s1/operator", "aura/detector/control", "aura/diagnosis")
OPEN = "aura/anomaly"
# Who may publish what (the rogue may publish nothing protected).
ALLOWED = {
    "operator": {"aura/dialog/s1/operator", "aura/detector/control"},
    "agent_b": {"aura/detector/control", "aura/diagnosis"},
    "rogue": set(),
}

pytestmark = pytest.mark.integration


def localised(name: str, certs: Path, into: Path, identity: str | None = None) -> Path:
    """A copy of a shipped config with its certificate paths pointing into the test's folder."""
    text = (DEPLOY / "zenoh" / f"{name}.json5").read_text().replace("/etc/aura/certs/", f"{certs}/")
    if identity:
        text = text.replace(f"{certs}/{name}.", f"{certs}/{identity}.")
    path = into / f"{identity or name}.json5"
    path.write_text(text)
    return path


def wait_for_line(process: subprocess.Popen[str], needle: str) -> None:
    assert process.stderr is not None
    end = time.monotonic() + DEADLINE
    seen = []
    while time.monotonic() < end:
        ready, _, _ = select.select([process.stderr], [], [], 0.2)
        if ready:
            line = process.stderr.readline()
            seen.append(line)
            if needle in line:
                return
            if not line and process.poll() is not None:
                break
    pytest.fail(f"router never said {needle!r}; it said: {''.join(seen)}")


@dataclass
class Link:
    endpoint: str
    config_dir: Path
    certs: Path

    def client(self, stack: ExitStack, config: str, service: str, identity: str | None = None) -> Bus:
        path = localised(config, self.certs, self.config_dir, identity)
        bus_config = BusConfig(zenoh=str(path), connect=[self.endpoint])
        return stack.enter_context(open_bus(bus_config, service))


@pytest.fixture(scope="module")
def link(tmp_path_factory: pytest.TempPathFactory, free_port: Callable[[], int]) -> Iterator[Link]:
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the certificates")
    base = tmp_path_factory.mktemp("acl")
    certs = base / "certs"
    subprocess.run(
        ["bash", str(DEPLOY / "make-certs.sh"), str(certs), "router", "topside", "operator", "agent_b", "rogue"],
        check=True, capture_output=True, env={"PATH": "/usr/bin:/bin", "ROUTER_HOSTS": "localhost,127.0.0.1"},
    )
    port = free_port()
    router_config = localised("router", certs, base)
    router = subprocess.Popen(
        [sys.executable, "-m", "aura.up", "router", "--zenoh", str(router_config),
         "--listen", f"tls/127.0.0.1:{port}"],
        stderr=subprocess.PIPE, text=True, process_group=0,
    )
    assert router.stderr is not None
    drain = threading.Thread(target=router.stderr.read, daemon=True)
    try:
        wait_for_line(router, "ready, listening on")
        drain.start()  # keep reading, so that the router never blocks on a full pipe
        yield Link(f"tls/localhost:{port}", base, certs)
    finally:
        router.send_signal(signal.SIGINT)
        try:
            router.wait(timeout=DEADLINE)
        except subprocess.TimeoutExpired:
            router.kill()
            router.wait()
        if drain.is_alive():
            drain.join(timeout=DEADLINE)
        router.stderr.close()


def wait_until(condition: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + DEADLINE
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"{what}: not before the deadline")


def test_only_the_entitled_identities_publish_on_protected_keys(link: Link) -> None:
    received: queue.Queue[tuple[str, str]] = queue.Queue()
    with ExitStack() as stack:
        memory = link.client(stack, "topside", "memory")
        stack.enter_context(memory.session.declare_subscriber(
            "aura/**", lambda s: received.put((str(s.key_expr), s.payload.to_bytes().decode()))))
        publishers = {
            "operator": link.client(stack, "operator", "operator"),
            "agent_b": link.client(stack, "agent_b", "agent_b"),
            # Any other peer, with a certificate from the same CA: a misconfigured or hostile service.
            "rogue": link.client(stack, "topside", "twin", identity="rogue"),
        }
        # Liveliness passes the router both ways: the subscriber sees every publisher's token.
        wait_until(lambda: {"operator", "agent_b", "twin"} <= memory.alive(), "every client's health token")

        arrived: dict[str, set[str]] = {}
        for who, bus in publishers.items():
            # A probe on an open key until it arrives: this publisher's path to the subscriber is up.
            got: set[str] = set()
            probe = f"{who}:probe"
            end = time.monotonic() + DEADLINE
            while probe not in got:
                assert time.monotonic() < end, f"{who}'s probe never arrived"
                bus.session.put(OPEN, probe)
                with suppress(queue.Empty):
                    got.add(received.get(timeout=0.2)[1])
            for key in PROTECTED:
                bus.session.put(key, who)
            # Samples from one session arrive in order: once the fence is in, nothing else is coming.
            fence = f"{who}:fence"
            bus.session.put(OPEN, fence)
            keys = set()
            while True:
                key, text = received.get(timeout=DEADLINE)
                if text == fence:
                    break
                if text == who:
                    keys.add(key)
            arrived[who] = keys

    assert arrived == ALLOWED


def test_queries_and_replies_pass_for_any_service(link: Link) -> None:
    with ExitStack() as stack:
        memory = link.client(stack, "topside", "memory")

        def answer(query: zenoh.Query) -> None:
            query.reply(query.key_expr, b"hits")

        stack.enter_context(memory.session.declare_queryable("aura/memory/search", answer))
        agent_a = link.client(stack, "topside", "agent_a")
        wait_until(lambda: "memory" in agent_a.alive(), "memory's health token")
        replies: list[bytes] = []
        end = time.monotonic() + DEADLINE
        while not replies and time.monotonic() < end:
            replies = [r.ok.payload.to_bytes() for r in agent_a.session.get("aura/memory/search", timeout=1.0)
                       if r.ok is not None]
        assert replies == [b"hits"]


def test_a_client_without_a_certificate_gets_no_link(link: Link) -> None:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{link.endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tls/root_ca_certificate", f'"{link.certs}/ca.pem"')
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf)
