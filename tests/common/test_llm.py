"""The LLM layer through the real ollama client against the project's fake Ollama server."""

import json
import threading

import msgspec
import ollama
import pytest

from aura.common.llm import (
    RULES,
    LLMSettings,
    LLMUnavailable,
    StructuredChat,
    answer_schema,
    backend_label,
    resolve_host,
)
from aura.lab.fakes.ollama_server import ChatCall, OllamaServer, Reply, example_for, violating


class Verdict(msgspec.Struct):
    label: str
    confidence: float
    notes: list[str] = []


GOOD = '{"label": "tether_snag", "confidence": 0.8}'


def chat(server: OllamaServer, timeout_s: float = 2.0, retries: int = 1) -> StructuredChat:
    settings = LLMSettings(backend="ollama", model="gemma3:4b", timeout_s=timeout_s, retries=retries)
    return StructuredChat(settings, host=server.host)


def test_a_valid_answer_is_decoded_and_the_request_carries_the_schema() -> None:
    with OllamaServer([GOOD]) as server:
        answer = chat(server).ask("be terse", "what is it?", Verdict)
        assert answer == Verdict(label="tether_snag", confidence=0.8)
        (call,) = server.calls
    assert call.model == "gemma3:4b"
    assert call.system == "be terse"
    assert call.user == "what is it?"
    assert call.format == answer_schema(Verdict)
    assert call.format["required"] == ["label", "confidence"]
    assert call.stream is True
    assert call.options["temperature"] == 0.0
    assert call.options["num_ctx"] == 8192  # a server's short default context would cut the prompt


def test_schema_is_self_contained() -> None:
    class Outer(msgspec.Struct):
        inner: Verdict

    schema = answer_schema(Outer)
    assert "$defs" not in schema
    assert "$ref" not in json.dumps(schema)
    assert schema["properties"]["inner"]["required"] == ["label", "confidence"]


@pytest.mark.parametrize("bad", ["invalid_json", "schema_violation"])
def test_one_invalid_answer_is_retried_with_the_problem_named(bad: str) -> None:
    with OllamaServer([Reply(mode=bad), GOOD]) as server:  # type: ignore[arg-type]
        client = chat(server)
        assert client.ask("s", "u", Verdict).label == "tether_snag"
        assert client.attempts == 2
        first, second = server.calls
    assert len(second.messages) == len(first.messages) + 2
    assert second.messages[-1]["role"] == "user"
    assert "invalid" in second.messages[-1]["content"]


@pytest.mark.parametrize("bad", ["invalid_json", "schema_violation"])
def test_invalid_twice_is_unavailable(bad: str) -> None:
    with OllamaServer(mode=bad) as server:  # type: ignore[arg-type]
        with pytest.raises(LLMUnavailable, match="invalid output 2x") as caught:
            chat(server).ask("s", "u", Verdict)
        assert len(server.calls) == 2
    assert backend_label(caught.value.reason).startswith("rules (deterministic, fallback: invalid output")


def test_a_validator_rejection_counts_as_invalid_output() -> None:
    with OllamaServer([GOOD, '{"label": "payload_shift", "confidence": 0.5}']) as server:
        answer = chat(server).ask("s", "u", Verdict,
                                  validate=lambda a: "not that one" if a.label == "tether_snag" else None)
        assert answer.label == "payload_shift"
        assert "not that one" in server.calls[1].messages[-1]["content"]


def test_http_500_is_unavailable() -> None:
    with OllamaServer(mode="http500") as server, pytest.raises(LLMUnavailable, match="500"):
        chat(server).ask("s", "u", Verdict)


def test_an_unknown_model_is_unavailable_with_the_servers_words() -> None:
    with OllamaServer(models=["llama3:8b"]) as server, pytest.raises(LLMUnavailable, match=r"404.*not found"):
        chat(server).ask("s", "u", Verdict)


def test_refused_connection_is_unavailable() -> None:
    with OllamaServer(mode="refused") as server:
        with pytest.raises(LLMUnavailable, match="unreachable"):
            chat(server).ask("s", "u", Verdict)
        assert server.calls == []


def test_dropped_connection_is_unavailable() -> None:
    with OllamaServer(mode="drop") as server, pytest.raises(LLMUnavailable, match="unreachable"):
        chat(server).ask("s", "u", Verdict)


@pytest.mark.parametrize("mode", ["slow", "trickle"])
def test_the_deadline_holds_for_a_slow_or_trickling_reply(mode: str) -> None:
    # trickle sends 8 bytes every 50 ms, so the reply takes seconds and never stops inside one line
    with OllamaServer([GOOD], mode=mode, delay_s=5.0, trickle_s=0.05) as server:  # type: ignore[arg-type]
        client = chat(server, timeout_s=0.5)
        with pytest.raises(LLMUnavailable, match=r"timeout after 0\.5 s"):
            client.ask("s", "u", Verdict)  # the whole reply would have come, late, had the deadline not held


def test_one_deadline_covers_the_retry() -> None:
    # the first answer is invalid and slow to arrive; the retry must not get a fresh deadline
    with OllamaServer([Reply(mode="invalid_json"), Reply(GOOD, mode="slow")], delay_s=5.0) as server:
        client = chat(server, timeout_s=0.6)
        with pytest.raises(LLMUnavailable, match="timeout"):
            client.ask("s", "u", Verdict)
        assert client.attempts == 2


def test_a_callable_answers_from_the_request() -> None:
    def answer(call: ChatCall) -> str:
        return json.dumps({"label": "echo", "confidence": 1.0, "notes": [call.user]})

    with OllamaServer(answer) as server:
        assert chat(server).ask("s", "hello", Verdict).notes == ["hello"]


def test_without_a_script_the_server_answers_the_schemas_example() -> None:
    with OllamaServer() as server:
        assert chat(server).ask("s", "u", Verdict) == Verdict(label="", confidence=0.0)


def test_the_mode_can_change_while_running() -> None:
    with OllamaServer([GOOD, GOOD]) as server:
        client = chat(server)
        client.ask("s", "u", Verdict)
        server.mode = "refused"
        with pytest.raises(LLMUnavailable, match="unreachable"):
            client.ask("s", "u", Verdict)


def test_other_endpoints_through_the_real_client() -> None:
    with OllamaServer() as server:
        client = ollama.Client(host=server.host)
        assert [m.model for m in client.list().models] == ["gemma3:4b", "gemma3:27b", "nomic-embed-text:latest"]
        reply = client.chat(model="gemma3:4b", messages=[{"role": "user", "content": "hi"}], stream=False,
                            format=answer_schema(Verdict))
        assert json.loads(reply.message.content or "") == {"label": "", "confidence": 0.0}
        texts = ["thruster weak", "thruster weak", "depth drift"]
        vectors = client.embed(model="nomic-embed-text", input=texts).embeddings
        assert server.embed_calls == [["thruster weak", "thruster weak", "depth drift"]]
    assert len(vectors[0]) == 768
    assert vectors[0] == vectors[1]
    assert abs(sum(v * v for v in vectors[0]) - 1.0) < 1e-9
    assert vectors[0] != vectors[2]


def test_version_endpoint() -> None:
    import httpx

    with OllamaServer() as server:
        assert httpx.get(f"{server.host}/api/version").json()["version"]


def test_schema_helpers() -> None:
    schema = answer_schema(Verdict)
    assert msgspec.convert(example_for(schema), Verdict) == Verdict(label="", confidence=0.0)
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert(violating(schema), Verdict)


def test_labels_and_host() -> None:
    assert backend_label() == RULES == "rules (deterministic)"
    assert backend_label("timeout after 2 s") == "rules (deterministic, fallback: timeout after 2 s)"
    assert len(backend_label("x" * 500)) <= 200
    settings = LLMSettings()
    assert resolve_host(settings, {"OLLAMA_HOST": "http://gpu:11434"}) == "http://gpu:11434"
    assert resolve_host(settings, {}) == "http://127.0.0.1:11434"
    assert resolve_host(LLMSettings(host="http://a:1"), {"OLLAMA_HOST": "http://b:2"}) == "http://a:1"


def test_settings_reject_nonsense() -> None:
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"backend": "gpt"}, LLMSettings)
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"timeout_s": 0}, LLMSettings)


def test_embedder_and_its_failures() -> None:
    from aura.common.llm import Embedder

    with OllamaServer(embed_dim=32) as server:
        embedder = Embedder(server.host)
        (vector,) = embedder.embed(["heading jumps"])
        assert len(vector) == 32
        server.mode = "http500"
        with pytest.raises(LLMUnavailable, match="500"):
            embedder.embed(["x"])
        server.mode = "refused"
        with pytest.raises(LLMUnavailable, match="unreachable"):
            embedder.embed(["x"])


def test_probe_says_what_is_wrong_before_any_anomaly() -> None:
    with OllamaServer() as server:
        assert chat(server).probe() is None
        # the model is then loaded in the background by a chat with no messages, as Ollama does it
        for _ in range(200):
            if server.calls:
                break
            threading.Event().wait(0.02)
        assert server.calls and server.calls[0].messages == []
    with OllamaServer(models=["llama3:8b"]) as server:
        assert "not pulled" in (chat(server).probe() or "")
    with OllamaServer(mode="refused") as server:
        assert "unreachable" in (chat(server).probe() or "")
