"""`aura console` in a real browser: headless Chromium drives the page while the real agent_a, agent_b (rules)
and memory run as processes on loopback, and this test publishes the anomalies as the detector would.

Each round: an anomaly on the bus, the page shows it; Agent A characterises it and Agent B opens a session; the
answer the pilot would give is clicked on the page, Agent B's next turn appears; the cause is confirmed with its
button, the conclusion and the stored lesson appear. Measured in the browser (the page's own clock, the
machine's wall clock): anomaly on the bus to the page showing it, and an answer clicked to Agent B's next turn
on the page. The figures are printed and written, with a screenshot, under var/console-browser/."""

import json
import math
import time
from pathlib import Path
from typing import Any

import pytest

from aura.common.bus import Inbox, open_bus
from aura.common.keys import session_id
from aura.common.schemas import Control, decode
from aura.common.taxonomy import load_taxonomy

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(600)]

ROUNDS = 20
LABELS = ("tether_snag", "thruster_failure", "payload_shift", "buoyancy_loss", "entanglement_drag")
OUT = Path(__file__).resolve().parents[2] / "var" / "console-browser"
DEADLINE = 30.0

# Records when each anomaly card and each turn is first on screen: at the frame after it entered the page,
# on the machine's wall clock (ms), and when each click came.
WATCH = """
window.__seen = {}; window.__clicks = [];
const mark = () => {
  const now = performance.timeOrigin + performance.now();
  for (const e of document.querySelectorAll('[data-anomaly], [data-turn], [data-diagnosis]')) {
    const key = e.dataset.anomaly !== undefined ? 'anomaly:' + e.dataset.anomaly
              : e.dataset.turn !== undefined ? 'turn:' + e.dataset.turn : 'diagnosis:' + e.dataset.diagnosis;
    if (!(key in window.__seen)) window.__seen[key] = now;
  }
};
new MutationObserver(() => requestAnimationFrame(mark)).observe(document.body, {subtree: true, childList: true});
document.addEventListener('click', (e) => window.__clicks.push(performance.timeOrigin + e.timeStamp), true);
// When the console has answered a click's request (it has published the pilot's turn by then).
window.__posted = [];
const post = window.fetch;
window.fetch = async (...args) => {
  const answer = await post(...args);
  window.__posted.push(performance.timeOrigin + performance.now());
  return answer;
};
mark();
"""


def p95(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[max(0, math.ceil(0.95 * len(ordered)) - 1)]


def test_the_pilot_answers_on_the_page_and_agent_b_answers_back(
    tmp_path: Path, free_port: Any, bus_root: str, peer: Any, aura: Any, wait_serving: Any, wait_for: Any,
    browser: Any, anomaly_with_window: Any,
) -> None:
    port, web_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {"AURA_BUS__ROOT": bus_root, "AURA_AGENT_B__PLOTS": "false"}
    taxonomy = load_taxonomy()
    logs = {name: tmp_path / f"{name}.log" for name in ("agent_b", "agent_a", "memory", "console")}
    with aura(["agent-b", "--listen", endpoint, "--state-dir", str(tmp_path / "state")], env=env,
              log=logs["agent_b"]) as agent_b, \
            aura(["memory", "--connect", endpoint, "--data-dir", str(tmp_path / "memory")], env=env,
                 log=logs["memory"]) as memory, \
            aura(["agent-a", "--connect", endpoint], env=env, log=logs["agent_a"]) as agent_a, \
            aura(["console", "--connect", endpoint, "--port", str(web_port)], env=env,
                 log=logs["console"]) as console, \
            open_bus(peer(bus_root, port), "detector") as bus:
        for proc, name in ((agent_b, "agent_b"), (memory, "memory"), (agent_a, "agent_a"), (console, "console")):
            wait_serving(bus, proc, logs[name], name, deadline=60.0)
        browser.open(f"http://127.0.0.1:{web_port}/")
        browser.eval(WATCH)
        wait_for(lambda: browser.eval("document.getElementById('conn').textContent") == "live", "the event stream")

        def seen(key: str) -> float | None:
            value = browser.eval(f"window.__seen[{json.dumps(key)}] ?? null")
            return None if value is None else float(value)

        def wait_seen(key: str) -> float:
            wait_for(lambda: seen(key) is not None, f"{key} on the page", deadline=DEADLINE)
            value = seen(key)
            assert value is not None
            return value

        shown, answered, confirmed, posted = [], [], [], []
        for n in range(ROUNDS):
            label = LABELS[n % len(LABELS)]
            anomaly = anomaly_with_window(label, n, anomaly_id=f"b{n:02d}-{label}", t=100.0 + 60.0 * n)
            sid = session_id(anomaly.vehicle, anomaly.id)
            put = time.time() * 1000.0
            bus.put(bus.keys.anomaly, anomaly)
            shown.append(wait_seen(f"anomaly:{anomaly.id}") - put)

            first = wait_seen(f"turn:{sid}:agent:0")
            assert first > 0
            wait_for(lambda sid=sid: browser.eval(
                f"document.querySelector('[data-turn=\"{sid}:agent:0\"]') !== null"), "the session shown")
            check = browser.eval(f"document.querySelector('[data-turn=\"{sid}:agent:0\"] [data-check]')"
                                 "?.dataset.check ?? null")
            turn = 0
            if check is not None:  # the answer the pilot finds, for the fault this anomaly is typical of
                value = taxonomy.check(check).expected_answer(label)
                if n == 0:  # the page as the pilot first sees it: the question, its answers as buttons
                    browser.screenshot(OUT / "console-question.png")
                clicks = browser.eval("window.__clicks.length")
                browser.click(f'[data-turn="{sid}:agent:0"] button[data-line="answer {check} {value}"]')
                wait_for(lambda clicks=clicks: browser.eval("window.__clicks.length") > clicks, "the click")
                clicked = browser.eval("window.__clicks[window.__clicks.length - 1]")
                answered.append(wait_seen(f"turn:{sid}:agent:2") - clicked)
                posted.append(browser.eval("window.__posted[window.__posted.length - 1]") - clicked)
                wait_seen(f"turn:{sid}:operator:1")  # the pilot's answer is in the transcript too
                turn = 2
            latest = f'[data-turn="{sid}:agent:{turn}"]'
            on_page = browser.eval(f"[...document.querySelectorAll('{latest} .hyp')].map(e => e.dataset.label)")
            truth = label if label in on_page else on_page[0]
            clicks = browser.eval("window.__clicks.length")
            browser.click(f'{latest} .hyp[data-label="{truth}"] button.confirm')
            wait_for(lambda clicks=clicks: browser.eval("window.__clicks.length") > clicks, "the click")
            clicked = browser.eval("window.__clicks[window.__clicks.length - 1]")
            confirmed.append(wait_seen(f"turn:{sid}:agent:{turn + 2}") - clicked)
            wait_for(lambda sid=sid: browser.eval(
                f"document.querySelector('[data-diagnosis=\"{sid}\"]')?.textContent.includes('stored in memory')"
                " ?? false"), f"the lesson of {sid} stored", deadline=DEADLINE)
            if n == 0:
                conclusion = browser.eval(f"document.querySelector('[data-turn=\"{sid}:agent:{turn + 2}\"]')"
                                          ".className")
                assert "conclusion" in conclusion
                lesson = browser.eval("document.querySelector('.lesson').textContent")
                assert "Root cause confirmed by the operator" in lesson or truth in lesson, lesson

        sessions = browser.eval("document.querySelectorAll('#f-sessions li').length")
        assert sessions == ROUNDS
        # The first session, picked from the list: its answer and its stored lesson, drawn with its picture.
        first_sid = session_id("rov1", f"b00-{LABELS[0]}")
        browser.click(f'#f-sessions li[data-select="s:{first_sid}"]')
        wait_for(lambda: browser.eval(f"document.querySelector('#focus h2')?.textContent.includes('{first_sid}')"),
                 "the first session shown")
        assert browser.eval("document.querySelectorAll('#focus svg.residuals polyline.twin').length") >= 2
        shot = browser.screenshot(OUT / "console.png")

        # The detector is told, as `aura operator nominal on` tells it.
        controls = Inbox()
        bus.subscribe(bus.keys.detector_control, controls, tag="control")
        message, end = None, time.monotonic() + DEADLINE
        while message is None:  # clicked again should the subscription not have reached the console yet
            assert time.monotonic() < end, "the detector was never told"
            browser.click('nav button[data-line="nominal on"]')
            wait_for(lambda: browser.eval("document.getElementById('reply').textContent")
                     == "told the detector: nominal on", "the console's answer")
            message = controls.get(timeout=2.0)
        control = decode(message.payload, Control)
        assert control.command == "nominal" and control.nominal is True

    assert len(answered) >= ROUNDS // 2, f"Agent B asked a check in only {len(answered)} of {ROUNDS} sessions"
    figures = {
        "rounds": ROUNDS,
        "anomaly_to_page_ms": {"p50": sorted(shown)[len(shown) // 2], "p95": p95(shown), "max": max(shown)},
        "answer_to_next_turn_ms": {"n": len(answered), "p50": sorted(answered)[len(answered) // 2],
                                   "p95": p95(answered), "max": max(answered)},
        "answer_to_published_ms": {"p50": sorted(posted)[len(posted) // 2], "p95": p95(posted)},
        "confirm_to_conclusion_ms": {"p50": sorted(confirmed)[len(confirmed) // 2], "p95": p95(confirmed),
                                     "max": max(confirmed)},
        "screenshots": [str(OUT / "console-question.png"), str(shot)],
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "figures.json").write_text(json.dumps(figures, indent=2) + "\n")
    print(f"\naura console in Chromium: {json.dumps(figures)}")
    print(f"screenshots: {OUT / 'console-question.png'} {shot}")
    assert figures["anomaly_to_page_ms"]["p95"] <= 500.0, figures
    assert figures["answer_to_next_turn_ms"]["p95"] <= 1000.0, figures
