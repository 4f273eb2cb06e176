"""Stand-ins for what surrounds AURA, for tests and benches: an Ollama-API server, typical and synthetic
anomalies, example characterisations."""
