"""The rules backend's calibrations: cue weights (`cues.py`) and case weighting (`cases.py`)."""
