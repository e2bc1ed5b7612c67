"""i2pbench: dataset preparation and benchmarking for image-to-point-cloud registration."""

__version__ = "0.1.0"
