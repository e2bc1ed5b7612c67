"""TUM RGB-D: the converter (`converter.py`) and the synthetic raw writer (`synth.py`)."""
