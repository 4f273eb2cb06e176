"""`aura console` as real processes on loopback, with the real `aura agent-b` and `aura operator`: two consoles and
the operator client stay consistent, since each shows what the bus holds; bad input is refused with a reason."""

import json
import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import msgspec
import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.keys import session_id
from aura.common.schemas import Diagnosis, DiagnosisAck, decode
from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for

pytestmark = pytest.mark.integration

DEADLINE = 30.0


def get_state(port: int) -> dict[str, Any]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/state", timeout=5) as answer:
        return json.load(answer)  # type: ignore[no-any-return]


def answers(port: int) -> bool:
    try:
        get_state(port)
    except urllib.error.URLError:
        return False
    return True


def post(port: int, body: bytes, **headers: str) -> tuple[int, str]:
    request = urllib.request.Request(f"http://127.0.0.1:{port}/act", data=body, method="POST",
                                     headers={"Content-Type": "application/json", **headers})
    try:
        with urllib.request.urlopen(request, timeout=5) as answer:
            return answer.status, json.load(answer)["message"]
    except urllib.error.HTTPError as exc:
        return exc.code, json.load(exc)["message"]


def act(port: int, line: str, session: str | None) -> tuple[int, str]:
    return post(port, json.dumps({"line": line, "session": session}).encode())


def fragment(port: int, item: str) -> str:
    return str(get_state(port)["fragments"].get(item, ""))


def test_two_consoles_and_the_operator_client_show_one_dialog(
    tmp_path: Path, free_port: Any, bus_root: str, peer: Any, aura: Any, wait_serving: Any, wait_for: Any,
    anomaly_with_window: Any,
) -> None:
    port, web1, web2 = free_port(), free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {"AURA_BUS__ROOT": bus_root, "AURA_AGENT_B__PLOTS": "false", "AURA_AGENT_B__SEARCH_TIMEOUT": "0.2"}
    logs = {name: tmp_path / f"{name}.log" for name in ("agent_b", "console1", "console2")}
    anomaly = anomaly_with_window("tether_snag", 3, anomaly_id="c1")
    sid = session_id(anomaly.vehicle, anomaly.id)
    item = f"s:{sid}"
    c = msgspec.structs.replace(characterisation_for("tether_snag", load_taxonomy(), seed=3, anomaly_id="c1"),
                                anomaly=anomaly)

    def console(web: int, log: str) -> Any:
        return aura(["console", "--connect", endpoint, "--port", str(web), "--log-level", "INFO"], env=env,
                    log=logs[log])

    with aura(["agent-b", "--listen", endpoint, "--state-dir", str(tmp_path / "state")], env=env,
              log=logs["agent_b"]) as agent_b, console(web1, "console1") as first, \
            open_bus(peer(bus_root, port), "memory") as bus:
        inbox = Inbox()
        bus.subscribe(bus.keys.diagnosis, inbox, tag="diagnosis")
        wait_serving(bus, agent_b, logs["agent_b"], "agent_b")
        wait_serving(bus, first, logs["console1"], "console")
        wait_for(lambda: "agent_b" in fragment(web1, "header").split('class="svc up"', 1)[-1][:40],
                 "agent_b up on the page")

        bus.put(bus.keys.anomaly, anomaly)
        wait_for(lambda: get_state(web1)["live"] == "a:c1", "the anomaly on the first console")
        assert "polyline" in fragment(web1, "a:c1")  # its picture

        bus.put(bus.keys.characterisation, c)
        wait_for(lambda: f'data-turn="{sid}:agent:0"' in fragment(web1, item), "agent_b's first turn")
        assert "a:c1" not in get_state(web1)["fragments"]  # the anomaly is in its session now

        with console(web2, "console2") as second:  # started after the session opened
            wait_for(lambda: second.poll() is None and answers(web2), "the second console's page")
            wait_for(lambda: f'data-turn="{sid}:agent:0"' in fragment(web2, item), "the history on a late console")

            code, said = act(web1, "context the vehicle pulls to port", sid)
            assert code == 200, said
            wait_for(lambda: f'data-turn="{sid}:agent:2"' in fragment(web2, item), "the agent's answer, seen by both")
            assert "the vehicle pulls to port" in fragment(web2, item)  # the first console's reply

            env_operator = {**os.environ, **env}
            env_operator.pop("AURA_CONFIG", None)
            confirm = subprocess.run([sys.executable, "-m", "aura", "operator", "--connect", endpoint, "send", sid,
                                      "confirm tether_snag"], capture_output=True, text=True, env=env_operator,
                                     timeout=DEADLINE, check=False)
            assert confirm.returncode == 0, confirm.stderr
            for web in (web1, web2):
                wait_for(lambda web=web: "concluded" in fragment(web, item), f"the conclusion on :{web}")
                assert "pilot · reply 2 · confirm" in fragment(web, item)

            diagnosis = None
            end = time.monotonic() + DEADLINE
            while diagnosis is None:
                assert time.monotonic() < end, "no diagnosis"
                message = inbox.get(timeout=0.5)
                if message is not None:
                    diagnosis = decode(message.payload, Diagnosis)
            bus.put(bus.keys.diagnosis_ack(sid), DiagnosisAck(session=sid, case_id="case-42", stored=True))
            for web in (web1, web2):
                wait_for(lambda web=web: "stored in memory as case <code>case-42</code>" in fragment(web, item),
                         f"the stored lesson on :{web}")
            assert diagnosis.corrected_characterisation[:40] in fragment(web2, item)

            # Refused, with a reason, and nothing sent: a concluded session, a label nobody knows, bad requests.
            assert act(web1, "answer tether_tension slack", sid) == (409, f"session {sid} is concluded")
            code, said = act(web1, "confirm gremlins", sid)
            assert code == 400 and "unknown label 'gremlins'" in said
            assert act(web1, "context hello", None)[0] == 400
            assert post(web1, b"{not json")[0] == 400
            assert post(web1, json.dumps({"line": 3}).encode())[0] == 400
            assert act(web1, "nominal on", None) == (200, "told the detector: nominal on")
            line = json.dumps({"line": "nominal off", "session": None}).encode()
            assert post(web1, line, **{"Content-Type": "text/plain"})[0] == 403  # what a form elsewhere can send
            assert post(web1, line, Origin="http://elsewhere.example")[0] == 403
            assert post(web1, line, Origin=f"http://127.0.0.1:{web1}")[0] == 200

            # A payload no one can read is logged, and the console goes on.
            bus.session.put(bus.keys.anomaly, b"\x93garbage")
            wait_for(lambda: "ignored a payload" in logs["console1"].read_text(), "the bad payload logged")
            assert get_state(web1)["fragments"][item]

            # The page's event stream: the whole state first, as one event.
            with urllib.request.urlopen(f"http://127.0.0.1:{web2}/events", timeout=5) as stream:
                assert stream.headers["Content-Type"] == "text/event-stream"
                line = stream.readline()
                assert line.startswith(b"data: ")
                event = json.loads(line[len(b"data: "):])
                assert item in event["set"] and event["drop"] == [] and event["reset"] is True
            with urllib.request.urlopen(f"http://127.0.0.1:{web2}/", timeout=5) as page:
                html = page.read().decode()
                assert "EventSource" in html and "http://" not in html and "https://" not in html  # offline


def test_a_port_in_use_and_a_bad_setting_say_so(tmp_path: Path, free_port: Any) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        env = {k: v for k, v in os.environ.items() if not k.startswith("AURA_")}
        run = subprocess.run([sys.executable, "-m", "aura", "console", "--port", str(port), "--connect",
                              f"tcp/127.0.0.1:{free_port()}"], capture_output=True, text=True, env=env,
                             timeout=DEADLINE, check=False, cwd=tmp_path)
        assert run.returncode == 2 and f"cannot serve the page on 127.0.0.1:{port}" in run.stderr, run.stderr
    bad = subprocess.run([sys.executable, "-m", "aura", "console"], capture_output=True, text=True,
                         env={**env, "AURA_CONSOLE__PORT": "70000"}, timeout=DEADLINE, check=False, cwd=tmp_path)
    assert bad.returncode == 2 and "port" in bad.stderr and "Traceback" not in bad.stderr, bad.stderr
    helped = subprocess.run([sys.executable, "-m", "aura", "console", "--help"], capture_output=True, text=True,
                            env={**env, "COLUMNS": "200"}, timeout=DEADLINE, check=False)
    assert "[default: 8470]" in helped.stdout and "[default: 127.0.0.1" in helped.stdout, helped.stdout
