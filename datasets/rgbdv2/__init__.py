"""RGB-D Scenes v2: the converter (`converter.py`) and the synthetic raw writer (`synth.py`)."""
