"""One fault, one session: the rule that decides whether a later anomaly joins an open session (agent_b.joining)."""

import msgspec

from aura.common.taxonomy import load_taxonomy
from aura.lab.fakes.examples import characterisation_for
from aura.services.agent_b.backend import RulesReasoner
from aura.services.agent_b.dialog import Dialogs, RamSessionStore, answer_turn
from aura.services.agent_b.joining import JoinRule, last_activity, verdict

TAX = load_taxonomy()


def make(rule: JoinRule | None = None) -> Dialogs:
    return Dialogs(load_taxonomy(), RulesReasoner(), lambda _text, _k: [], RamSessionStore(), join=rule)


def opened(dialogs: Dialogs, label: str, seed: int, t: float) -> str:
    return dialogs.on_characterisation(characterisation_for(label, TAX, seed=seed, t=t)).turns[0].session


def test_an_unanswered_session_does_not_swallow_an_unlike_anomaly() -> None:
    dialogs = make()
    false_alarm = opened(dialogs, "tether_snag", 1, t=100.0)  # the pilot never answers it
    out = dialogs.on_characterisation(characterisation_for("thruster_failure", TAX, seed=2, t=110.0))
    assert out.turns and out.turns[0].session != false_alarm
    assert {s for s, session in dialogs.sessions.items() if session.is_open} == {false_alarm, out.turns[0].session}
    # each has its own ranking: the real fault's is not the false alarm's
    assert dialogs.belief(dialogs.sessions[out.turns[0].session])["thruster_failure"] > \
        dialogs.belief(dialogs.sessions[false_alarm])["thruster_failure"]


def test_an_alike_anomaly_joins_while_the_session_is_active() -> None:
    dialogs = make()
    sid = opened(dialogs, "tether_snag", 1, t=100.0)
    out = dialogs.on_characterisation(characterisation_for("tether_snag", TAX, seed=2, t=150.0))
    assert [turn.session for turn in out.turns] == [sid]
    assert len(dialogs.sessions[sid].anomaly_ids) == 2


def test_a_quiet_session_takes_no_more_anomalies_and_an_answer_wakes_it() -> None:
    rule = JoinRule(similarity=0.6, quiet_s=60.0)
    dialogs = make(rule)
    sid = opened(dialogs, "tether_snag", 1, t=100.0)
    late = characterisation_for("tether_snag", TAX, seed=2, t=161.0)
    assert not verdict(dialogs.sessions[sid], late, rule).joins
    dialogs.on_operator(answer_turn(sid, "tether_tension", "caught_pulling", turn=1, t=150.0))
    assert last_activity(dialogs.sessions[sid]) == 150.0
    assert verdict(dialogs.sessions[sid], late, rule).joins
    quiet = characterisation_for("tether_snag", TAX, seed=3, t=300.0)
    out = dialogs.on_characterisation(quiet)
    assert out.turns[0].session != sid and len(dialogs.sessions) == 2


def test_the_thresholds_come_from_the_rule() -> None:
    anything = make(JoinRule(similarity=0.0, quiet_s=1e9))
    sid = opened(anything, "tether_snag", 1, t=100.0)
    out = anything.on_characterisation(characterisation_for("buoyancy_loss", TAX, seed=2, t=5000.0))
    assert out.turns[0].session == sid
    strict = make(JoinRule(similarity=1.01, quiet_s=1e9))
    first = opened(strict, "tether_snag", 1, t=100.0)
    alike = characterisation_for("tether_snag", TAX, seed=2, t=101.0)
    assert strict.on_characterisation(alike).turns[0].session != first


def test_an_anomaly_already_in_a_concluded_session_opens_nothing() -> None:
    dialogs = make()
    sid = opened(dialogs, "tether_snag", 1, t=100.0)
    joined = characterisation_for("tether_snag", TAX, seed=2, t=101.0)
    dialogs.on_characterisation(joined)
    dialogs.on_operator(msgspec.structs.replace(answer_turn(sid, "x", "y", turn=1), kind="false_alarm", answer=None))
    assert not dialogs.sessions[sid].is_open
    # a restarted Agent A characterises its detector's cached anomalies again: nothing new opens
    assert not dialogs.on_characterisation(joined)
    assert len(dialogs.sessions) == 1
