"""Agent A, the state anomaly characterisation agent: ``aura.anomaly/1`` in, ``aura.characterisation/1`` out.

``characterise`` (pure) writes the characterisation, by an LLM over Ollama or by the deterministic rules;
``service`` moves payloads on and off the bus; ``cli`` is ``aura agent-a``; ``bench`` its figures.
"""
