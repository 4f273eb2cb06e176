"""The one LLM interface of the agents: structured chat over the real ollama client, or nothing at all.

``StructuredChat.ask`` sends a system and a user message with ``format`` set to the JSON schema of the
answer Struct, validates the reply on our side (servers do not always enforce the schema), retries once
on invalid output and keeps one deadline over every attempt, a trickling reply included. Whatever goes
wrong ends in :class:`LLMUnavailable` with a short reason, and the caller answers with the
deterministic backend instead, labelled with :func:`backend_label`.

The ollama client is imported when a chat is made, so importing this module stays cheap.
"""

import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping
from typing import Annotated, Any, Literal, TypeVar

import msgspec

log = logging.getLogger("aura.llm")

RULES = "rules (deterministic)"
DEFAULT_HOST = "http://127.0.0.1:11434"
OLLAMA_HOST_ENV = "OLLAMA_HOST"
_LABEL_MAX = 200  # schemas.Name's bound: a backend label must fit in a payload

T = TypeVar("T", bound=msgspec.Struct)
Validator = Callable[[Any], str | None]


class LLMSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """How an agent talks to its LLM; one ``[<agent>.llm]`` table in the configuration file."""

    backend: Literal["rules", "ollama"] = "rules"
    host: str | None = None  # None: the entry point passes OLLAMA_HOST, else the local default
    model: str = "gemma3:4b"
    timeout_s: Annotated[float, msgspec.Meta(gt=0.0)] = 30.0  # one deadline for the answer, retries included
    retries: Annotated[int, msgspec.Meta(ge=0, le=5)] = 1  # extra attempts after invalid output
    temperature: Annotated[float, msgspec.Meta(ge=0.0, le=2.0)] = 0.0
    keep_alive: str | None = "10m"
    num_predict: Annotated[int, msgspec.Meta(ge=16)] | None = 1024
    # Ollama's default context (2048 tokens on many servers) would cut an agent's prompt short, silently.
    num_ctx: Annotated[int, msgspec.Meta(ge=512)] | None = 8192


class LLMUnavailable(Exception):  # noqa: N818  (the name says what the caller falls back from)
    """No usable answer: unreachable, past the deadline, an error reply, or invalid output every time."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def backend_label(fallback: str | None = None) -> str:
    """How a deterministic answer names itself, with the reason when it stands in for the LLM."""
    if fallback is None:
        return RULES
    label = f"rules (deterministic, fallback: {' '.join(fallback.split())})"
    return label if len(label) <= _LABEL_MAX else label[: _LABEL_MAX - 4] + "...)"


def llm_label(model: str) -> str:
    return f"ollama ({model})"[:_LABEL_MAX]


def resolve_host(settings: LLMSettings, environ: Mapping[str, str]) -> str:
    """The Ollama host: the setting, else OLLAMA_HOST from the entry point's environment, else local."""
    return settings.host or environ.get(OLLAMA_HOST_ENV) or DEFAULT_HOST


def answer_schema(answer_type: type[msgspec.Struct]) -> dict[str, Any]:
    """The JSON schema Ollama's ``format`` takes: the Struct's schema with its definitions inlined."""
    schema = msgspec.json.schema(answer_type)
    defs: dict[str, Any] = schema.pop("$defs", {})

    def inline(node: Any) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                return inline(defs[ref.removeprefix("#/$defs/")])
            return {k: inline(v) for k, v in node.items()}
        if isinstance(node, list):
            return [inline(v) for v in node]
        return node

    result = inline(schema)
    assert isinstance(result, dict)
    return result


class _Attempt:
    """One chat request running on a worker thread, so the caller's deadline holds even mid-read."""

    def __init__(self, run: Callable[[threading.Event], str]) -> None:
        self.cancel = threading.Event()
        self._result: queue.Queue[tuple[str | None, BaseException | None]] = queue.Queue(maxsize=1)
        self._thread = threading.Thread(target=self._main, args=(run,), name="aura-llm", daemon=True)
        self._thread.start()

    def _main(self, run: Callable[[threading.Event], str]) -> None:
        try:
            self._result.put((run(self.cancel), None))
        except BaseException as exc:  # noqa: BLE001  (handed to the caller's thread, not swallowed)
            self._result.put((None, exc))

    def wait(self, timeout: float) -> str:
        try:
            text, error = self._result.get(timeout=max(0.0, timeout))
        except queue.Empty:
            self.cancel.set()  # the worker stops at its next chunk; its socket times out otherwise
            raise TimeoutError from None
        if error is not None:
            raise error
        assert text is not None
        return text


class _CancelledError(Exception):
    pass


class StructuredChat:
    """Chat with one Ollama model that must answer with JSON of a given msgspec Struct."""

    def __init__(self, settings: LLMSettings, host: str | None = None) -> None:
        import ollama  # heavy (pydantic); only agents that use the LLM pay for it

        self.settings = settings
        self.host = host or settings.host or DEFAULT_HOST
        self.model = settings.model
        self.label = llm_label(settings.model)
        # The socket timeout only bounds an abandoned worker; the caller's deadline is the worker wait.
        self._client = ollama.Client(host=self.host, timeout=settings.timeout_s + 1.0)
        self._ollama = ollama
        self.attempts = 0  # attempts the last ask made, for logs and benches

    def close(self) -> None:
        self._client.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> "StructuredChat":
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def probe(self, timeout_s: float = 2.0) -> str | None:
        """None when the server answers and has the model; else what is wrong, for one clear log line."""

        def run(_cancel: threading.Event) -> str:
            names = [m.model or "" for m in self._client.list().models]
            wanted = {self.model, f"{self.model}:latest"}
            return "" if wanted & set(names) else f"model {self.model} is not pulled on {self.host}"

        try:
            problem = _Attempt(run).wait(timeout_s) or None
            if problem is None:
                threading.Thread(target=self._load, name="aura-llm-load", daemon=True).start()
            return problem
        except TimeoutError:
            return f"{self.host} did not answer within {timeout_s:g} s"
        except self._ollama.ResponseError as exc:
            return f"{self.host} answered {exc.status_code}: {exc.error}"[:200]
        except Exception as exc:
            if isinstance(exc, ConnectionError | OSError) or _is_transport_error(exc):
                return f"{self.host} is unreachable ({type(exc).__name__})"
            raise

    def _load(self) -> None:
        """Have the server load the model now (a chat with no messages does), not on the first anomaly."""
        import httpx

        try:
            self._client.chat(model=self.model, messages=[], keep_alive=self.settings.keep_alive)
            log.info("%s is loaded", self.label)
        except (self._ollama.ResponseError, ConnectionError, OSError, httpx.HTTPError, ValueError) as exc:
            log.info("%s could not be preloaded: %s", self.label, exc)

    def ask(self, system: str, user: str, answer_type: type[T], validate: Validator | None = None) -> T:
        """The model's answer as ``answer_type``, or LLMUnavailable saying why there is none.

        ``validate`` may add checks the schema cannot express (a label from the taxonomy, a check id
        from the catalogue); it returns None when the answer is fine, else what is wrong, which counts
        as invalid output.
        """
        deadline = time.monotonic() + self.settings.timeout_s
        schema = answer_schema(answer_type)
        messages: list[dict[str, str]] = [{"role": "system", "content": system}, {"role": "user", "content": user}]
        problem = ""
        self.attempts = 0
        for _attempt in range(1 + self.settings.retries):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            self.attempts += 1
            text = self._one(messages, schema, remaining)
            try:
                answer = msgspec.json.decode(text, type=answer_type)
                problem = (validate(answer) or "") if validate else ""
            except (msgspec.DecodeError, msgspec.ValidationError) as exc:
                problem = str(exc)
            if not problem:
                return answer
            log.info("%s gave invalid output (%s); %s", self.label, problem,
                     "retrying" if _attempt < self.settings.retries else "giving up")
            messages = [*messages, {"role": "assistant", "content": text[:4000]},
                        {"role": "user", "content": f"That answer was invalid: {problem}. Reply again with "
                                                    "only a JSON object that follows the given schema."}]
        if problem and self.attempts == 1 + self.settings.retries:
            raise LLMUnavailable(f"invalid output {self.attempts}x: {problem}"[:160])
        raise LLMUnavailable(f"timeout after {self.settings.timeout_s:g} s")

    def _one(self, messages: list[dict[str, str]], schema: dict[str, Any], remaining: float) -> str:
        options: dict[str, Any] = {"temperature": self.settings.temperature}
        if self.settings.num_predict is not None:
            options["num_predict"] = self.settings.num_predict
        if self.settings.num_ctx is not None:
            options["num_ctx"] = self.settings.num_ctx

        def run(cancel: threading.Event) -> str:
            parts: list[str] = []
            stream = self._client.chat(model=self.model, messages=messages, format=schema, stream=True,
                                       options=options, keep_alive=self.settings.keep_alive)
            for chunk in stream:
                if cancel.is_set():
                    raise _CancelledError
                parts.append(chunk.message.content or "")
                if chunk.done:
                    break
            return "".join(parts)

        attempt = _Attempt(run)
        try:
            return attempt.wait(remaining)
        except TimeoutError:
            raise LLMUnavailable(f"timeout after {self.settings.timeout_s:g} s") from None
        except self._ollama.ResponseError as exc:
            detail = " ".join(str(exc.error).split())[:100]
            raise LLMUnavailable(f"ollama error {exc.status_code}: {detail}") from None
        except (ConnectionError, OSError) as exc:
            raise LLMUnavailable(f"unreachable at {self.host}: {type(exc).__name__}") from None
        except Exception as exc:  # the client raises httpx errors on a broken stream
            if _is_timeout(exc):  # the socket gave up a moment before the deadline did
                raise LLMUnavailable(f"timeout after {self.settings.timeout_s:g} s") from None
            if _is_transport_error(exc):
                raise LLMUnavailable(f"unreachable at {self.host}: {type(exc).__name__}") from None
            if isinstance(exc, ValueError):  # a line of the stream that is not JSON
                raise LLMUnavailable(f"malformed reply from {self.host}: {exc}"[:160]) from None
            raise


def _is_timeout(exc: BaseException) -> bool:
    import httpx

    return isinstance(exc, httpx.TimeoutException)


def _is_transport_error(exc: BaseException) -> bool:
    import httpx

    return isinstance(exc, httpx.TransportError | httpx.StreamError)


class Embedder:
    """Text embeddings from Ollama's /api/embed, with the same failure contract as the chat."""

    def __init__(self, host: str, model: str = "nomic-embed-text", timeout_s: float = 10.0) -> None:
        import ollama

        self.host = host
        self.model = model
        self._ollama = ollama
        self._client = ollama.Client(host=host, timeout=timeout_s)

    def embed(self, texts: list[str]) -> list[list[float]]:
        try:
            response = self._client.embed(model=self.model, input=texts)
        except self._ollama.ResponseError as exc:
            raise LLMUnavailable(f"ollama error {exc.status_code}: {exc.error}"[:160]) from None
        except (ConnectionError, OSError) as exc:
            raise LLMUnavailable(f"unreachable at {self.host}: {type(exc).__name__}") from None
        except Exception as exc:
            if _is_transport_error(exc):
                raise LLMUnavailable(f"unreachable at {self.host}: {type(exc).__name__}") from None
            raise
        vectors = [list(map(float, v)) for v in response.embeddings]
        if len(vectors) != len(texts):
            raise LLMUnavailable(f"{len(vectors)} embeddings for {len(texts)} texts")
        return vectors

    def close(self) -> None:
        self._client.close()  # type: ignore[no-untyped-call]
