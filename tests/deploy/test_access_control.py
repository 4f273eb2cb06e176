"""TLS and access control on the link, with the shipped configs: a real router process (`aura router`
on deploy/zenoh/router.json5) on a free port, certificates made by deploy/make-certs.sh, and clients
opened through AURA's own bus adapter with deploy/zenoh/<identity>.json5.

Each identity (vehicle, topside, agent_b, memory, operator) tries every action the table in deploy/README.md
denies it: publishing on a key that is not its own, receiving a key meant for others, asking a queryable it may
not ask, answering one that is not its own; each is refused while the entitled ones pass. A rogue with a
certificate from the same CA is refused everything.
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
IDENTITIES = ("vehicle", "topside", "agent_b", "memory", "operator", "rogue")
# key: (who may publish it, who may receive it), as deploy/README.md says
PUBSUB = {
    "aura/telemetry/real": ({"vehicle"}, {"vehicle"}),
    "aura/telemetry/twin": ({"vehicle"}, {"vehicle"}),
    "aura/anomaly": ({"vehicle"}, {"topside", "operator"}),
    "aura/characterisation": ({"topside"}, {"agent_b"}),
    "aura/dialog/s1/agent": ({"agent_b"}, {"topside", "operator"}),
    "aura/dialog/s1/operator": ({"operator"}, {"agent_b", "operator"}),
    "aura/diagnosis": ({"agent_b"}, {"memory"}),
    "aura/diagnosis/ack/s1": ({"memory"}, {"agent_b"}),
    "aura/detector/control": ({"operator", "agent_b"}, {"vehicle"}),
}
# queryable: (who may answer it, who may ask it)
QUERIES = {
    "aura/memory/search": ("memory", {"topside"}),
    "aura/knowledge/search": ("memory", {"agent_b"}),
    "aura/dialog/s1/history": ("agent_b", {"operator"}),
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
        ["bash", str(DEPLOY / "make-certs.sh"), str(certs), "router", *IDENTITIES],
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


def config_of(identity: str) -> str:
    return identity if identity in ("vehicle", "topside", "agent_b", "memory", "operator") else "topside"


def clients(stack: ExitStack, link: Link) -> dict[str, Bus]:
    return {who: link.client(stack, config_of(who), "operator", identity=who) for who in IDENTITIES}


def test_each_identity_publishes_and_receives_only_its_own_keys(link: Link) -> None:
    received: queue.Queue[tuple[str, str, str]] = queue.Queue()
    with ExitStack() as stack:
        buses = clients(stack, link)
        for who, bus in buses.items():
            # what came through the router only: a session hears its own publications locally
            stack.enter_context(bus.session.declare_subscriber(
                "aura/**", lambda s, who=who: received.put((who, str(s.key_expr), s.payload.to_bytes().decode())),
                allowed_origin=zenoh.Locality.REMOTE))
        # the entitled paths first, until each entitled receiver hears each key: then every link is up
        expected = {(r, key, f"{p}>{key}") for key, (pubs, rcvs) in PUBSUB.items() for p in pubs for r in rcvs
                    if r != p}
        got: set[tuple[str, str, str]] = set()
        end = time.monotonic() + 3 * DEADLINE
        while not expected <= got:
            assert time.monotonic() < end, f"entitled samples never arrived: {sorted(expected - got)}"
            for key, (pubs, _rcvs) in PUBSUB.items():
                for p in pubs:
                    buses[p].session.put(key, f"{p}>{key}")
            with suppress(queue.Empty):
                while True:
                    got.add(received.get(timeout=0.3))
        # then every forbidden publication, and once more every entitled one as a fence on each path
        for key, (pubs, _rcvs) in PUBSUB.items():
            for who in IDENTITIES:
                if who not in pubs:
                    buses[who].session.put(key, f"{who}>{key}!")
        fences = {(r, key, f"{p}>{key}#") for key, (pubs, rcvs) in PUBSUB.items() for p in pubs for r in rcvs
                  if r != p}
        for key, (pubs, _rcvs) in PUBSUB.items():
            for p in pubs:
                buses[p].session.put(key, f"{p}>{key}#")
        seen: set[tuple[str, str, str]] = set()
        end = time.monotonic() + DEADLINE
        while not fences <= seen and time.monotonic() < end:
            with suppress(queue.Empty):
                seen.add(received.get(timeout=0.3))
        with suppress(queue.Empty):  # and what may still be on its way
            while True:
                seen.add(received.get(timeout=0.5))
    assert fences <= seen
    refused = {(who, key, text) for who, key, text in seen if text.endswith("!")}
    assert refused == set(), f"forbidden publications arrived: {sorted(refused)}"
    leaked = {(who, key) for who, key, _text in seen | got if who not in PUBSUB[key][1]}
    assert leaked == set(), f"identities received keys that are not theirs: {sorted(leaked)}"


def test_only_the_entitled_ask_and_only_the_owner_answers(link: Link) -> None:
    with ExitStack() as stack:
        buses = clients(stack, link)
        for key, (owner, _askers) in QUERIES.items():
            for who, bus in buses.items():
                # the owner answers; every other identity tries to answer too, with a forgery
                text = b"genuine" if who == owner else f"forged by {who}".encode()
                stack.enter_context(bus.session.declare_queryable(
                    key, lambda q, text=text: q.reply(q.key_expr, text), complete=False,
                    allowed_origin=zenoh.Locality.REMOTE))
        answers: dict[tuple[str, str], set[bytes]] = {}
        for key, (_owner, askers) in QUERIES.items():
            for asker in askers:  # until the genuine answer comes: the path is up
                end = time.monotonic() + 3 * DEADLINE
                got: set[bytes] = set()
                while b"genuine" not in got:
                    assert time.monotonic() < end, f"{asker} never heard {key}'s owner"
                    got |= {r.ok.payload.to_bytes() for r in buses[asker].session.get(key, timeout=1.0)
                            if r.ok is not None}
                answers[(asker, key)] = got
            for who in IDENTITIES:
                if who not in askers:
                    answers[(who, key)] = {r.ok.payload.to_bytes() for r in buses[who].session.get(key, timeout=1.0)
                                           if r.ok is not None}
    for (who, key), got in answers.items():
        assert got == ({b"genuine"} if who in QUERIES[key][1] else set()), (who, key, got)


def test_memory_answers_agent_a_through_the_shipped_configs(link: Link) -> None:
    with ExitStack() as stack:
        memory = link.client(stack, "memory", "memory")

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


def test_a_late_subscriber_catches_up_through_the_router_from_the_owner_only(link: Link) -> None:
    from aura.common.bus import Inbox
    from aura.common.schemas import Characterisation, decode
    from aura.common.taxonomy import load_taxonomy
    from aura.lab.fakes.examples import characterisation_for

    genuine = characterisation_for("tether_snag", load_taxonomy(), seed=1)
    forged = characterisation_for("buoyancy_loss", load_taxonomy(), seed=2)
    with ExitStack() as stack:
        agent_a = link.client(stack, "topside", "agent_a")
        rogue = link.client(stack, "topside", "twin", identity="rogue")
        agent_a.put(agent_a.keys.characterisation, genuine)  # into its cache: nobody listens yet
        rogue.put(rogue.keys.characterisation, forged)
        agent_b = link.client(stack, "agent_b", "agent_b")
        inbox = Inbox()
        agent_b.subscribe(agent_b.keys.characterisation, inbox, tag="c")
        got: list[str] = []
        end = time.monotonic() + 3 * DEADLINE
        while genuine.anomaly.id not in got:
            assert time.monotonic() < end, "the cached characterisation never reached the late subscriber"
            if (m := inbox.get(timeout=0.2)) is not None:
                got.append(decode(m.payload, Characterisation).anomaly.id)
        while (m := inbox.get(timeout=1.0)) is not None:
            got.append(decode(m.payload, Characterisation).anomaly.id)
    assert got == [genuine.anomaly.id]
