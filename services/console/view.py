"""The console's page, drawn from :class:`~aura.services.console.state.ConsoleState`: HTML fragments and an inline
SVG of each anomaly's residuals (pure: no Zenoh, no HTTP). Every text from the bus is escaped here.

A page holds fragments by name (``header``, ``sessions``, and one per item); :class:`Fragments` renders an item
again only when its revision moved, and :func:`changes` says what a page that has ``old`` must be sent.
"""

import html
import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from importlib.resources import files
from typing import Any

from aura.common.channels import CHANNELS
from aura.common.plots import top_channels, trace_threshold
from aura.common.schemas import Anomaly, Characterisation, Diagnosis, DialogTurn, Telemetry
from aura.common.taxonomy import Taxonomy
from aura.common.text import printable
from aura.services.console.state import ConsoleState

# What the page shows of each part.
EVIDENCE = 4  # evidence lines under a hypothesis bar
HYPOTHESES = 6  # bars
SHARES = 4  # channels named with their share of MD²



def esc(text: object) -> str:
    """Text from the bus as HTML: markup escaped and control characters (terminal escapes among them) shown as
    escapes, as the terminal clients show them."""
    return html.escape(printable(text), quote=True)


def page() -> str:
    return (files("aura.services.console") / "data" / "page.html").read_text(encoding="utf-8")


# --- the residual picture ----------------------------------------------------------------------------

WIDTH = 640
PANEL = 78  # height of one channel's panel
LEFT = 150  # room for the channel's name and range
RIGHT = 8
GAP = 14


def shown(channel: str, value: float) -> float:
    """Angles in degrees, the rest in SI as the payload has it."""
    ch = CHANNELS.get(channel)
    return math.degrees(value) if ch is not None and ch.unit.startswith("rad") else value


def shown_unit(unit: str) -> str:
    if unit.startswith("rad"):
        return unit.replace("rad", "deg")
    return "µs" if unit == "us" else unit


def _series(samples: Sequence[Telemetry], channel: str) -> list[tuple[float, float]]:
    points = [(s.t, shown(channel, s.values[channel].value)) for s in samples if channel in s.values]
    ch = CHANNELS.get(channel)
    if ch is not None and ch.angle:  # unwrapped, so that 359 to 1 degree is not drawn as a fall
        out: list[tuple[float, float]] = []
        for t, v in points:
            prev = out[-1][1] if out else v
            out.append((t, prev + (v - prev + 180.0) % 360.0 - 180.0))
        return out
    return points


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _polyline(points: list[tuple[float, float]], x: Any, y: Any, css: str) -> str:
    if not points:
        return ""
    coords = " ".join(f"{x(t):.1f},{y(v):.1f}" for t, v in points)
    return f'<polyline class="{css}" points="{coords}"/>'


def anomaly_svg(anomaly: Anomaly) -> str:
    """The channels that carry most of MD² (vehicle against twin) and MD² against the threshold, around onset."""
    channels = [c for c in top_channels(anomaly) if any(c in s.values for s in anomaly.window_real)]
    times = [s.t for s in (*anomaly.window_real, *anomaly.window_twin)] + [p.t for p in anomaly.trace]
    if not times or not (channels or anomaly.trace):
        return '<p class="muted">The detector sent no window of samples with this anomaly: no picture.</p>'
    t0, t1 = min(times), max(times)
    span = (t1 - t0) or 1.0
    panels = len(channels) + (1 if anomaly.trace else 0)
    height = panels * (PANEL + GAP) + 22

    def x(t: float) -> float:
        return LEFT + (t - t0) / span * (WIDTH - LEFT - RIGHT)

    parts = [f'<svg class="residuals" viewBox="0 0 {WIDTH} {height}" width="{WIDTH}" height="{height}" role="img" '
             f'aria-label="residuals of anomaly {esc(anomaly.id)}">',
             '<g class="legend"><line class="real" x1="150" y1="9" x2="175" y2="9"/><text x="180" y="13">vehicle'
             '</text><line class="twin" x1="240" y1="9" x2="265" y2="9"/><text x="270" y="13">twin</text>'
             '<line class="onset" x1="320" y1="3" x2="320" y2="15"/><text x="325" y="13">onset</text></g>']
    top = 22
    for channel in channels:
        real, twin = _series(anomaly.window_real, channel), _series(anomaly.window_twin, channel)
        values = [v for _, v in (*real, *twin)]
        lo, hi = min(values), max(values)
        pad = (hi - lo) * 0.1 or max(abs(hi) * 0.05, 1e-6)
        lo, hi = lo - pad, hi + pad
        base = top

        def y(v: float, base: float = base, lo: float = lo, hi: float = hi) -> float:
            return base + PANEL - (v - lo) / (hi - lo) * PANEL

        unit = next((s.values[channel].unit for s in anomaly.window_real if channel in s.values), "")
        share = anomaly.contributions.get(channel, 0.0)
        parts.append(f'<g class="panel" data-channel="{esc(channel)}">'
                     f'<rect x="{LEFT}" y="{base}" width="{WIDTH - LEFT - RIGHT}" height="{PANEL}"/>'
                     f'<text class="name" x="4" y="{base + 14}">{esc(channel)}</text>'
                     f'<text x="4" y="{base + 30}">{share:.0%} of MD²</text>'
                     f'<text x="{LEFT - 4}" y="{base + 10}" text-anchor="end">{_fmt(hi)}</text>'
                     f'<text x="{LEFT - 4}" y="{base + PANEL}" text-anchor="end">{_fmt(lo)}</text>'
                     f'<text x="4" y="{base + 46}">{esc(shown_unit(unit))}</text>'
                     + _polyline(twin, x, y, "twin") + _polyline(real, x, y, "real") + "</g>")
        top += PANEL + GAP
    if anomaly.trace:
        md2 = [max(p.md2, 1e-3) for p in anomaly.trace]
        threshold = trace_threshold(anomaly)
        logs = [math.log10(v) for v in md2] + ([math.log10(threshold)] if threshold else [])
        lo, hi = min(logs) - 0.1, max(logs) + 0.1
        base = top

        def ly(v: float, base: float = base, lo: float = lo, hi: float = hi) -> float:
            return base + PANEL - (math.log10(max(v, 1e-3)) - lo) / (hi - lo) * PANEL

        raised = "" if threshold is not None else f" (raised by the {esc(anomaly.test)} test)"
        parts.append(f'<g class="panel md2"><rect x="{LEFT}" y="{base}" width="{WIDTH - LEFT - RIGHT}" '
                     f'height="{PANEL}"/><text class="name" x="4" y="{base + 14}">MD²</text>'
                     f'<text x="4" y="{base + 30}">log scale{raised}</text>'
                     + _polyline([(p.t, p.md2) for p in anomaly.trace], x, ly, "real"))
        if threshold is not None:
            parts.append(f'<line class="threshold" x1="{LEFT}" x2="{WIDTH - RIGHT}" y1="{ly(threshold):.1f}" '
                         f'y2="{ly(threshold):.1f}"/><text x="{LEFT - 4}" y="{ly(threshold) + 4:.1f}" '
                         f'text-anchor="end">threshold {_fmt(threshold)}</text>')
        parts.append("</g>")
        top += PANEL + GAP
    onset = x(anomaly.onset_t)
    parts.append(f'<line class="onset" x1="{onset:.1f}" x2="{onset:.1f}" y1="20" y2="{top - GAP}"/>'
                 f'<text x="{LEFT}" y="{height - 2}">{t0 - anomaly.onset_t:+.1f} s</text>'
                 f'<text x="{WIDTH - RIGHT}" y="{height - 2}" text-anchor="end">{t1 - anomaly.onset_t:+.1f} s '
                 "from onset (vehicle time)</text></svg>")
    return "".join(parts)


Picture = Callable[[Anomaly], str]


# --- the parts of an item ----------------------------------------------------------------------------


def _button(line: str, label: str, session: str | None, css: str = "") -> str:
    target = f' data-session="{esc(session)}"' if session else ""
    return f'<button class="{css}" data-line="{esc(line)}"{target}>{esc(label)}</button>'


def _title(taxonomy: Taxonomy, label: str) -> str:
    fault = taxonomy.faults.get(label)
    return fault.title if fault else label.replace("_", " ")


def anomaly_card(anomaly: Anomaly, picture: Picture = anomaly_svg) -> str:
    shares = sorted(anomaly.contributions.items(), key=lambda kv: kv[1], reverse=True)[:SHARES]
    moved = ", ".join(f"{esc(c)} carries {s:.0%}" for c, s in shares if s >= 0.005)
    test = "the settled velocity changed under unchanged sticks" if anomaly.test == "hold" else \
        "the autopilot's outputs stepped under unchanged sticks" if anomaly.test == "outputs" else \
        "the two water-pressure sensors parted" if anomaly.test == "depths" else \
        "the compass's field stepped under unchanged sticks" if anomaly.test == "compass" else \
        "vehicle and twin parted"
    return (f'<section class="card anomaly" data-anomaly="{esc(anomaly.id)}"><h3>Anomaly {esc(anomaly.id)}</h3>'
            f'<p>{test}: MD² {anomaly.md2:.1f} against a threshold of {anomaly.threshold:.1f} '
            f'({anomaly.dof} degrees of freedom), {esc(anomaly.mode or "mode unknown")}; '
            f'onset at {anomaly.onset_t:.1f} s, raised {anomaly.detected_t - anomaly.onset_t:.2f} s later.</p>'
            + (f"<p>Of the deviation (MD²), {moved}.</p>" if moved else "")
            + picture(anomaly) + "</section>")


def characterisation_card(c: Characterisation, taxonomy: Taxonomy) -> str:
    out = [f'<section class="card agent-a" data-characterised="{esc(c.anomaly.id)}"><h3>Agent A</h3>'
           f"<p>{esc(c.text)}</p>"]
    if c.suspected is not None:
        out.append(f"<p>Suspected: <b>{esc(_title(taxonomy, c.suspected.label))}</b> "
                   f"(<code>{esc(c.suspected.label)}</code>), {c.suspected.confidence:.0%}.</p>")
    if c.check and c.check in taxonomy.checks:
        out.append(f"<p>Suggested check: {esc(taxonomy.check(c.check).title)}.</p>")
    if c.retrieved:
        cases = "".join(f"<li><code>{esc(r.case_id)}</code> {esc(_title(taxonomy, r.label))}, "
                        f"{r.score:.2f} alike{': ' + esc(r.lesson) if r.lesson else ''}</li>" for r in c.retrieved)
        out.append(f"<p>Past cases:</p><ul>{cases}</ul>")
    out.append(f'<p class="muted">{esc(c.backend)}{" " + esc(c.model) if c.model else ""}, '
               f"{c.elapsed_ms:.0f} ms</p></section>")
    return "".join(out)


def hypotheses_bars(turn: DialogTurn, taxonomy: Taxonomy, actions: bool) -> str:
    rows = []
    for h in turn.hypotheses[:HYPOTHESES]:
        evidence = "".join(f"<li>{esc(e)}</li>" for e in h.evidence[:EVIDENCE])
        buttons = (_button(f"confirm {h.label}", "confirm", turn.session, "confirm")
                   + _button(f"reject {h.label}", "reject", turn.session, "reject")) if actions else ""
        rows.append(f'<div class="hyp" data-label="{esc(h.label)}"><div class="hname">'
                    f"{esc(_title(taxonomy, h.label))} <code>{esc(h.label)}</code></div>"
                    f'<div class="bar"><span style="width:{h.probability * 100:.1f}%"></span></div>'
                    f'<div class="p">{h.probability:.0%}</div><div class="acts">{buttons}</div>'
                    + (f"<details><summary>evidence</summary><ul>{evidence}</ul></details>" if evidence else "")
                    + "</div>")
    return f'<div class="hyps">{"".join(rows)}</div>' if rows else ""


def check_asked(turn: DialogTurn, taxonomy: Taxonomy, actions: bool) -> str:
    if not turn.check or turn.check not in taxonomy.checks:
        return ""
    check = taxonomy.check(turn.check)
    answers = "".join(_button(f"answer {check.id} {a}", a.replace("_", " "), turn.session, "answer")
                      for a in check.answers) if actions else ""
    return (f'<div class="check" data-check="{esc(check.id)}"><h4>Check: {esc(check.title)}</h4>'
            f'<p>{esc(check.ask)}</p><div class="answers">{answers}</div></div>')


def turn_html(turn: DialogTurn, number: int, latest: bool, is_open: bool, taxonomy: Taxonomy) -> str:
    """One turn; the agent's latest, while the session is open, with its bars and its buttons."""
    tag = f'data-turn="{esc(turn.session)}:{turn.who}:{turn.turn}"'
    if turn.who == "operator":
        return (f'<div class="turn operator" {tag}><span class="who">pilot · reply {number} · {esc(turn.kind)}'
                f"</span> {esc(turn.text)}</div>")
    actions = latest and is_open
    body = hypotheses_bars(turn, taxonomy, actions) + check_asked(turn, taxonomy, actions) if latest else ""
    return (f'<div class="turn agent {esc(turn.kind)}{" latest" if latest else ""}" {tag}>'
            f'<span class="who">Agent B · {esc(turn.kind)}</span><p>{esc(turn.text)}</p>{body}'
            f'<p class="muted">{esc(turn.backend or "")}</p></div>')


def dialog_html(state: ConsoleState, session: str) -> str:
    turns = state.sessions.ordered(session)
    last = state.sessions.last_agent(session)
    is_open = state.sessions.is_open(session)
    out, replies = [], 0
    for turn in turns:
        if turn.who == "operator":
            replies += 1
        out.append(turn_html(turn, replies, turn is last, is_open, state.taxonomy))
    actions = ""
    if is_open:
        actions = ('<div class="actions">' + _button("false alarm", "false alarm", session, "false-alarm")
                   + "</div>")
    return f'<section class="card dialog"><h3>Dialog with Agent B</h3>{"".join(out)}{actions}</section>'


def diagnosis_card(d: Diagnosis, state: ConsoleState) -> str:
    ack = state.acks.get(d.session)
    if d.false_alarm or d.root_cause is None:
        head = "False alarm: the pilot judged this normal running."
    else:
        head = (f"Confirmed: <b>{esc(_title(state.taxonomy, d.root_cause.label))}</b> "
                f"(<code>{esc(d.root_cause.label)}</code>){', a cause new to AURA' if d.root_cause.new else ''}.")
    if ack is None:
        stored = "awaiting memory's acknowledgement"
    elif ack.stored:
        stored = f"stored in memory as case <code>{esc(ack.case_id or '?')}</code>"
    else:
        stored = f"memory did not store it: {esc(ack.error or 'no reason given')}"
    replies = f"{d.turns} {'reply' if d.turns == 1 else 'replies'} from the pilot"
    return (f'<section class="card diagnosis" data-diagnosis="{esc(d.session)}"><h3>Diagnosis</h3><p>{head} '
            f"After {replies}.</p><h4>Lesson ({stored})</h4>"
            f'<p class="lesson">{esc(d.corrected_characterisation)}</p></section>')


def item_html(state: ConsoleState, item: str, picture: Picture = anomaly_svg) -> str:
    kind, _, name = item.partition(":")
    notice = state.notices.get(item)
    out = [f'<p class="notice">{esc(notice)}</p>' if notice else ""]
    if kind == "a":
        anomaly = state.anomalies[name]
        out.append(f'<h2>Anomaly {esc(name)} <span class="state">waiting for a session</span></h2>')
        out.append(anomaly_card(anomaly, picture))
        c = state.characterisations.get(name)
        out.append(characterisation_card(c, state.taxonomy) if c else
                   '<p class="muted">Agent A has not characterised it yet.</p>')
        return "".join(out)
    status = "open" if state.sessions.is_open(name) else "concluded"
    out.insert(0, f'<h2>Session {esc(name)} <span class="state {status}">{status}</span></h2>')
    diagnosis = state.diagnoses.get(name)
    if diagnosis is not None:
        out.append(diagnosis_card(diagnosis, state))
    seen = []
    for aid in [a for a in state.anomalies if state.session_of.get(a) == name]:
        seen.append(anomaly_card(state.anomalies[aid], picture))
        c = state.characterisations.get(aid)
        if c is not None:
            seen.append(characterisation_card(c, state.taxonomy))
    # What was seen beside what to do about it, so that the check and its buttons need no scrolling.
    out.append(f'<div class="columns"><div class="seen">{"".join(seen)}</div>'
               f'<div class="talk">{dialog_html(state, name)}</div></div>')
    return "".join(out)


def sessions_html(state: ConsoleState) -> str:
    rows = []
    for item in state.items():
        kind, _, name = item.partition(":")
        if kind == "a":
            rows.append(f'<li data-select="{esc(item)}" class="pending"><b>anomaly {esc(name)}</b>'
                        "<span>waiting for a session</span></li>")
            continue
        last = state.sessions.last_agent(name)
        lead = f"{_title(state.taxonomy, last.hypotheses[0].label)} {last.hypotheses[0].probability:.0%}" \
            if last and last.hypotheses else ""
        status = "open" if state.sessions.is_open(name) else "concluded"
        d = state.diagnoses.get(name)
        if d is not None:
            lead = "false alarm" if d.false_alarm or d.root_cause is None else \
                f"confirmed: {_title(state.taxonomy, d.root_cause.label)}"
        rows.append(f'<li data-select="{esc(item)}" class="{status}"><b>{esc(name)}</b>'
                    f"<span>{status} · {esc(lead)}</span></li>")
    return f'<ul class="sessions">{"".join(rows)}</ul>' if rows else '<p class="muted">No session yet.</p>'


WATCHED = ("detector", "agent_a", "agent_b", "memory")


def header_html(state: ConsoleState) -> str:
    dots = "".join(f'<span class="svc {"up" if s in state.up else "down"}" title="{s}">{s}</span>' for s in WATCHED)
    return f'<span class="services">{dots}</span>'


# --- what a page is sent --------------------------------------------------------------------------------


class Fragments:
    """The page's fragments now; an item is drawn again only when its revision moved since it was drawn."""

    def __init__(self, pictures: int = 256) -> None:
        self._drawn: dict[str, tuple[int, str]] = {}
        self._whole: tuple[int, dict[str, Any]] | None = None
        self._pictures: OrderedDict[tuple[str, str, int], str] = OrderedDict()
        self._keep = pictures

    def picture(self, anomaly: Anomaly) -> str:
        """An anomaly's picture, drawn once: an anomaly never changes, and its picture is most of an item."""
        key = (anomaly.vehicle, anomaly.id, anomaly.seq)
        svg = self._pictures.get(key)
        if svg is None:
            svg = self._pictures[key] = anomaly_svg(anomaly)
            while len(self._pictures) > self._keep:
                self._pictures.popitem(last=False)
        return svg

    def snapshot(self, state: ConsoleState) -> dict[str, Any]:
        if self._whole is not None and self._whole[0] == state.revision:
            return self._whole[1]
        fragments = {"header": header_html(state), "sessions": sessions_html(state)}
        items = state.items()
        for item in items:
            at = state.changed_at.get(item, 0)
            drawn = self._drawn.get(item)
            if drawn is None or drawn[0] != at:
                drawn = self._drawn[item] = (at, item_html(state, item, self.picture))
            fragments[item] = drawn[1]
        for gone in set(self._drawn) - set(items):
            del self._drawn[gone]
        whole = {"revision": state.revision, "live": state.live(), "fragments": fragments}
        self._whole = (state.revision, whole)
        return whole


def changes(old: dict[str, str], new: dict[str, Any]) -> dict[str, Any]:
    """What a page holding ``old`` fragments is sent to show ``new``: the fragments that differ, those gone."""
    fragments: dict[str, str] = new["fragments"]
    return {"revision": new["revision"], "live": new["live"],
            "set": {k: v for k, v in fragments.items() if old.get(k) != v},
            "drop": [k for k in old if k not in fragments]}

