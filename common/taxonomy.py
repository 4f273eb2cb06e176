"""The fault taxonomy and the check catalogue, read from the project's data files.

Both are data, not code: ``common/data/faults.toml`` and ``common/data/checks.toml``. Causes that an
operator confirmed and the taxonomy did not know are kept by memory and can be added with
:meth:`Taxonomy.with_label`.
"""

from functools import cache
from importlib.resources import files
from typing import Literal

import msgspec

from aura.common.tomlfile import parse_toml

PaperClass = Literal["thruster_disturbance", "rotational_motion", "vertical_motion", "other"]
PAPER_CLASSES: tuple[str, ...] = ("thruster_disturbance", "rotational_motion", "vertical_motion")
UNKNOWN = "unknown"


class Magnitude(msgspec.Struct, frozen=True, kw_only=True):
    param: str
    value: float
    unit: str


class Fault(msgspec.Struct, frozen=True, kw_only=True):
    label: str
    title: str
    paper_class: PaperClass
    description: str
    pattern: str = ""
    channels: tuple[str, ...] = ()
    cues: dict[str, float] = {}  # the pattern, machine-readable: weight per signature cue (reasoning/clues.py)
    min_magnitude: Magnitude | None = None
    example: str = ""
    confirm: tuple[str, ...] = ()
    rule_out: tuple[str, ...] = ()
    sources: tuple[str, ...] = ()
    learned: bool = False  # confirmed by an operator, not shipped with AURA


class Check(msgspec.Struct, frozen=True, kw_only=True):
    id: str
    title: str
    ask: str
    answers: tuple[str, ...]
    normal: str
    expect: dict[str, str] = {}
    sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.normal not in self.answers:
            raise ValueError(f"check {self.id}: normal answer {self.normal!r} is not among its answers")
        for label, answer in self.expect.items():
            if answer not in self.answers:
                raise ValueError(f"check {self.id}: {label} expects {answer!r}, not among its answers")

    def expected_answer(self, label: str) -> str:
        """The answer this check gives when ``label`` is the cause."""
        return self.expect.get(label, self.normal)


class _FaultsFile(msgspec.Struct):
    fault: list[Fault]


class _ChecksFile(msgspec.Struct):
    check: list[Check]


class Taxonomy(msgspec.Struct, frozen=True):
    faults: dict[str, Fault]
    checks: dict[str, Check]

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(self.faults)

    def fault(self, label: str) -> Fault:
        try:
            return self.faults[label]
        except KeyError:
            raise ValueError(f"unknown fault label {label!r}; known: {', '.join(self.faults)}") from None

    def check(self, check_id: str) -> Check:
        try:
            return self.checks[check_id]
        except KeyError:
            raise ValueError(f"unknown check {check_id!r}; known: {', '.join(self.checks)}") from None

    def with_label(self, label: str, description: str) -> "Taxonomy":
        """The taxonomy with an operator-confirmed cause it did not know."""
        if label in self.faults:
            return self
        learned = Fault(label=label, title=label.replace("_", " "), paper_class="other",
                        description=description, learned=True)
        return Taxonomy({**self.faults, label: learned}, self.checks)


def _load(name: str, kind: type[msgspec.Struct]) -> msgspec.Struct:
    text = (files("aura.common") / "data" / name).read_bytes()
    return parse_toml(text.decode(), kind, f"data file {name}")


@cache
def load_taxonomy() -> Taxonomy:
    faults = _load("faults.toml", _FaultsFile)
    checks = _load("checks.toml", _ChecksFile)
    assert isinstance(faults, _FaultsFile)
    assert isinstance(checks, _ChecksFile)
    taxonomy = Taxonomy({f.label: f for f in faults.fault}, {c.id: c for c in checks.check})
    for fault in taxonomy.faults.values():
        for check_id in (*fault.confirm, *fault.rule_out):
            taxonomy.check(check_id)
    for check in taxonomy.checks.values():
        for label in check.expect:
            taxonomy.fault(label)
    return taxonomy
